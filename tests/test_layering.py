"""The layering rules of CONTRIBUTING.md, checked on the source (AST) and at import time.

* The pipeline stages (io, robot, models, perception, regions, planning, sim, contact) never import
  facewash.systems, facewash.hardware, facewash.viz or facewash.cli: not at module level, not
  lazily inside a function, not via ``from facewash import viz``, not via a relative import,
  not via ``importlib.import_module("facewash.viz...")``.
* ``cli.py`` is a thin layer: only the standard library at module level, no numerical
  library anywhere, every library entry point imported lazily, and each ``_cmd_*`` function
  is lazy imports plus one delegating ``return``, or a few straight-line steps (load the
  config, call the stage, print its summary) that end in a return.
* Every public module-level function in facewash/ has a docstring and type hints (return and
  parameters).

Offenders are listed as file:line in the assertion messages.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

import facewash

PKG = Path(facewash.__file__).resolve().parent
ROOT = PKG.parent
STAGES = ("io", "robot", "models", "perception", "regions", "planning", "sim", "contact")
FORBIDDEN = ("facewash.systems", "facewash.hardware", "facewash.viz", "facewash.cli")
NUMERIC = ("numpy", "scipy", "pydrake", "open3d", "cv2", "mediapipe", "PIL", "matplotlib")


@dataclass(frozen=True)
class Import:
    """One imported module name (fully resolved) and where the import statement is."""

    module: str
    path: Path
    line: int
    lazy: bool  # inside a function or class body

    def where(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_package(path: Path) -> bool:
    return path.name == "__init__.py"


def _resolve_relative(path: Path, level: int, module: str | None) -> str:
    """Absolute module name of ``from <level dots><module> import ...`` written in ``path``."""
    base = _module_name(path).split(".")
    if not _is_package(path):
        base = base[:-1]  # a module's own package
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join(base + ([module] if module else []))


def _imports(path: Path, source: str | None = None) -> list[Import]:
    """Every module the file ``path`` imports, anywhere in its body (``from a import b``
    yields both ``a`` and ``a.b``, since ``b`` may be a sub-module). ``source`` replaces the
    file's text (to test the checker)."""
    text = path.read_text(encoding="utf-8") if source is None else source
    tree = ast.parse(text, filename=str(path))
    found: list[Import] = []

    def visit(node: ast.AST, lazy: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = lazy or isinstance(
                child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)
            )
            if isinstance(child, ast.Import):
                for a in child.names:
                    found.append(Import(a.name, path, child.lineno, lazy))
            elif isinstance(child, ast.ImportFrom):
                mod = (
                    _resolve_relative(path, child.level, child.module)
                    if child.level
                    else (child.module or "")
                )
                found.append(Import(mod, path, child.lineno, lazy))
                for a in child.names:
                    if a.name != "*":
                        found.append(Import(f"{mod}.{a.name}", path, child.lineno, lazy))
            elif isinstance(child, ast.Call):
                f = child.func
                name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
                if (
                    name in ("import_module", "__import__")
                    and child.args
                    and isinstance(child.args[0], ast.Constant)
                    and isinstance(child.args[0].value, str)
                ):
                    found.append(Import(child.args[0].value, path, child.lineno, True))
            visit(child, inner)

    visit(tree, False)
    return found


def _is_under(module: str, prefix: str) -> bool:
    return module == prefix or module.startswith(prefix + ".")


def _stage_files() -> list[Path]:
    files = [PKG / "__init__.py"]  # runs on every ``import facewash.<stage>``
    for stage in STAGES:
        d = PKG / stage
        assert d.is_dir(), f"stage package facewash/{stage} is missing"
        files += sorted(d.rglob("*.py"))
    return files


def test_import_resolution_understands_every_spelling() -> None:
    """The checker itself: each way of spelling a forbidden import is caught (guards against
    the layering test passing because it cannot see an import)."""
    sample = PKG / "planning" / "__probe__.py"  # never written: only its path is used
    src = (
        "import facewash.viz.plots\n"
        "from facewash import hardware\n"
        "from ..systems import station\n"
        "from . import cli_like\n"
        "def f():\n"
        "    from facewash.cli import main\n"
        "    import importlib\n"
        "    importlib.import_module('facewash.viz')\n"
    )
    tree_imports = _imports(sample, source=src)
    assert _resolve_relative(sample, 2, "systems") == "facewash.systems"
    assert _resolve_relative(sample, 1, None) == "facewash.planning"
    assert _resolve_relative(PKG / "planning" / "__init__.py", 1, "x") == "facewash.planning.x"
    mods = {i.module for i in tree_imports}
    assert {
        "facewash.viz.plots",
        "facewash.hardware",
        "facewash.systems.station",
        "facewash.planning.cli_like",
        "facewash.cli",
        "facewash.viz",
    } <= mods
    flagged = [i for i in tree_imports if any(_is_under(i.module, b) for b in FORBIDDEN)]
    assert {i.line for i in flagged} == {1, 2, 3, 6, 8}
    assert any(i.lazy and i.module == "facewash.cli" for i in tree_imports)
    assert not any(i.lazy and i.module == "facewash.viz.plots" for i in tree_imports)


def test_pipeline_stages_never_import_systems_hardware_viz_or_cli() -> None:
    offenders = [
        f"{imp.where()} imports {imp.module}{' (lazily)' if imp.lazy else ''}"
        for path in _stage_files()
        for imp in _imports(path)
        if any(_is_under(imp.module, bad) for bad in FORBIDDEN)
    ]
    assert not offenders, "pipeline stage imports a forbidden layer:\n" + "\n".join(offenders)


def test_importing_every_stage_module_loads_no_forbidden_layer() -> None:
    """At run time too (catches imports the AST cannot see, e.g. computed names): import
    every module of every stage in a fresh interpreter, then look at sys.modules."""
    mods = sorted({_module_name(p) for p in _stage_files()})
    code = (
        "import importlib, sys\n"
        f"for m in {mods!r}:\n"
        "    importlib.import_module(m)\n"
        f"bad = sorted(m for m in sys.modules if m.split('.')[:2] in "
        f"{[b.split('.') for b in FORBIDDEN]!r})\n"
        "print('\\n'.join(bad))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=600
    )
    assert out.returncode == 0, out.stderr[-3000:]
    loaded = [m for m in out.stdout.split() if m]
    assert not loaded, "importing the pipeline stages loaded: " + ", ".join(loaded)


def _cli_tree() -> tuple[Path, ast.Module]:
    path = PKG / "cli.py"
    return path, ast.parse(path.read_text(encoding="utf-8"), filename=str(path))


def test_cli_is_a_thin_layer() -> None:
    path, tree = _cli_tree()
    rel = path.relative_to(ROOT)
    problems: list[str] = []
    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    for imp in _imports(path):
        top = imp.module.split(".")[0]
        if top in NUMERIC:
            problems.append(f"{imp.where()} imports {imp.module} (numerics belong in the library)")
        elif not imp.lazy and top not in stdlib and imp.module != "facewash":
            problems.append(f"{imp.where()} imports {imp.module} at module level (import lazily)")
        elif imp.lazy and top not in stdlib and top != "facewash":
            problems.append(f"{imp.where()} imports third-party {imp.module}")
    cmds = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name.startswith("_cmd_")]
    assert len(cmds) >= 8, f"{rel}: expected one _cmd_* per sub-command, found {len(cmds)}"
    for fn in cmds:
        body = [s for s in fn.body if not isinstance(s, ast.Expr) or not _is_str(s.value)]
        imports = [s for s in body if isinstance(s, ast.ImportFrom)]
        rest = [s for s in body if not isinstance(s, ast.ImportFrom)]
        # Either 'lazy import + return library_call(...)', or the argument handling of a
        # stage command: a few straight-line steps (assignments and calls, no branches or
        # loops) that end in a return.
        straight = all(isinstance(s, ast.Assign | ast.Expr) for s in rest[:-1])
        ok = (
            imports
            and all((s.module or "").startswith("facewash.") for s in imports)
            and 1 <= len(rest) <= 8
            and straight
            and isinstance(rest[-1], ast.Return)
            and (len(rest) > 1 or _is_delegating_call(rest[-1].value))
        )
        if not ok:
            problems.append(
                f"{rel}:{fn.lineno} {fn.name} is not 'lazy import + return library_call(...)' "
                "nor a few straight-line steps ending in a return"
            )
    # No loops/comprehensions doing work outside build_parser's sub-command registration.
    for fn in [n for n in tree.body if isinstance(n, ast.FunctionDef)]:
        if fn.name in ("build_parser", "main"):
            continue
        for node in ast.walk(fn):
            if isinstance(node, (ast.For, ast.While, ast.ListComp, ast.GeneratorExp)):
                problems.append(f"{rel}:{node.lineno} loop in {fn.name} (logic belongs in a stage)")
    assert not problems, "cli.py is not thin:\n" + "\n".join(problems)


def _is_str(node: ast.AST) -> bool:
    return isinstance(node, ast.Constant) and isinstance(node.value, str)


def _is_delegating_call(node: ast.AST | None) -> bool:
    """``f(args)`` or ``int(f(args) or 0)``-like: a call whose arguments are plain names,
    attributes of ``args`` or constants (no computation in the CLI)."""
    if not isinstance(node, ast.Call):
        return False
    for a in [*node.args, *(k.value for k in node.keywords)]:
        if isinstance(a, (ast.Name, ast.Constant, ast.Attribute)):
            continue
        return False
    return True


def test_cli_help_imports_no_numerics() -> None:
    """``facewash --help`` must stay fast: building the parser loads no numerical library."""
    code = (
        "import sys\n"
        "from facewash.cli import build_parser\n"
        "build_parser().format_help()\n"
        f"print(' '.join(sorted(m for m in sys.modules if m.split('.')[0] in {NUMERIC!r})))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "", "building the CLI parser imported: " + out.stdout


def _public_functions() -> list[tuple[Path, ast.FunctionDef | ast.AsyncFunctionDef]]:
    found = []
    for path in sorted(PKG.rglob("*.py")):
        if path.name.startswith("_") and path.name != "__init__.py":
            continue  # a private module
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in tree.body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not (
                node.name.startswith("_")
            ):
                found.append((path, node))
    return found


def test_public_functions_have_docstrings_and_return_types() -> None:
    fns = _public_functions()
    assert len(fns) > 50, f"found only {len(fns)} public functions: is the scan broken?"
    problems = []
    for path, fn in fns:
        missing = [
            what
            for what, bad in (
                ("docstring", not ast.get_docstring(fn)),
                ("return type", fn.returns is None),
            )
            if bad
        ]
        if missing:
            problems.append(
                f"{path.relative_to(ROOT)}:{fn.lineno} {fn.name}: no {' and no '.join(missing)}"
            )
    assert not problems, f"{len(problems)} public functions lack a docstring/return type:\n" + (
        "\n".join(problems)
    )


def test_public_functions_have_typed_parameters() -> None:
    """House rule "type hints on public functions": every parameter too (``self``-less
    module-level functions, so every parameter counts)."""
    problems = []
    for path, fn in _public_functions():
        args = [*fn.args.posonlyargs, *fn.args.args, *fn.args.kwonlyargs]
        args += [a for a in (fn.args.vararg, fn.args.kwarg) if a is not None]
        untyped = [a.arg for a in args if a.annotation is None]
        if untyped:
            problems.append(
                f"{path.relative_to(ROOT)}:{fn.lineno} {fn.name}: untyped {', '.join(untyped)}"
            )
    assert not problems, f"{len(problems)} public functions have untyped parameters:\n" + (
        "\n".join(problems)
    )


@pytest.mark.parametrize("stage", STAGES)
def test_stage_package_exists_and_has_a_docstring(stage: str) -> None:
    init = PKG / stage / "__init__.py"
    assert init.is_file(), f"facewash/{stage}/__init__.py is missing"
    assert ast.get_docstring(ast.parse(init.read_text(encoding="utf-8"))), (
        f"facewash/{stage}/__init__.py has no module docstring (say what the stage does)"
    )
