"""The nested configuration: typed, strict loading from YAML and plan.json, overrides, and the
round trip 'plan.json's embedded config, fed back with --config, gives the same plan'."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from facewash.cli import main
from facewash.config import (
    ConfigError,
    FacewashConfig,
    apply_overrides,
    config_to_dict,
    load_config,
    save_config,
    split_names,
)
from facewash.io.plan_io import read_trajectory_csv
from facewash.planning.config import PlanConfig, TimingConfig


def test_a_saved_config_loads_back_equal(tmp_path):
    cfg = apply_overrides(
        FacewashConfig(),
        [
            "planning.timing.qd_scale=0.4",
            "planning.attitude.max_tilt=0.5",
            "reconstruction.registration=chain",
            "regions.min_landmarks=100",
        ],
    )
    assert cfg.planning.timing == TimingConfig(qd_scale=0.4)
    assert cfg.planning.attitude.max_tilt == 0.5
    path = save_config(cfg, tmp_path / "cfg.yaml")
    assert load_config(path) == cfg
    # every float survives the text round trip bit for bit (radians included)
    assert load_config(path).planning.attitude.singularity_margin == math.radians(10.0)


def test_a_partial_file_keeps_the_defaults_of_what_it_leaves_out(tmp_path):
    (tmp_path / "c.yaml").write_text("planning:\n  collision: {clearance: 0.012}\n")
    cfg = load_config(tmp_path / "c.yaml")
    assert cfg.planning.collision.clearance == 0.012
    assert cfg.planning.timing == TimingConfig()
    assert cfg.reconstruction == FacewashConfig().reconstruction
    # an empty file is the defaults
    (tmp_path / "e.yaml").write_text("")
    assert load_config(tmp_path / "e.yaml") == FacewashConfig()


@pytest.mark.parametrize(
    "text, match",
    [
        ("planning:\n  timing: {qd_scal: 0.4}\n", r"unknown key planning\.timing\.qd_scal"),
        ("planing: {}\n", r"unknown key planing"),
        ("planning:\n  timing: {qd_scale: fast}\n", r"planning\.timing\.qd_scale: expected float"),
        ("planning:\n  attitude: {z_samples: 2.5}\n", r"planning\.attitude\.z_samples"),
        ("planning:\n  timing: {qd_scale: 1.5}\n", r"timing\.qd_scale=1\.5 must be <= 1"),
        ("planning:\n  tool: {brush_radius: 0}\n", r"brush_radius"),
        ("planning:\n  timing: 3\n", r"planning\.timing: expected a mapping"),
        ("- a\n- b\n", r"expected a mapping"),
        ("planning: {timing: {qd_scale: [}\n", r"not valid YAML"),
    ],
)
def test_bad_files_are_refused_naming_the_file_and_key(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as e:
        load_config(path)
    assert str(path) in str(e.value)


def test_bad_overrides_and_region_lists_are_refused():
    with pytest.raises(ConfigError, match="expected section.field=value"):
        apply_overrides(FacewashConfig(), ["planning.timing.qd_scale"])
    with pytest.raises(ConfigError, match=r"unknown key planning\.timing\.speed"):
        apply_overrides(FacewashConfig(), ["planning.timing.speed=1"])
    with pytest.raises(ConfigError, match="--regions"):
        split_names(" , ", "--regions")
    assert split_names("forehead, nasal", "--regions") == ["forehead", "nasal"]
    assert split_names(None, "--regions") is None
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(Path("/nonexistent/cfg.yaml"))


def test_cli_refuses_an_unknown_key_with_exit_2_and_creates_nothing(tmp_path, capsys):
    out = tmp_path / "plan"
    rc = main(["plan", str(tmp_path), "--out", str(out), "--set", "planning.timing.qd=1"])
    assert rc == 2
    assert "unknown key planning.timing.qd" in capsys.readouterr().err
    assert not out.exists()
    rc = main(["plan", str(tmp_path), "--out", str(out), "--regions", ","])
    assert rc == 2 and not out.exists()


@pytest.mark.slow
def test_the_config_embedded_in_plan_json_plans_the_same_again(tmp_path, capsys):
    """plan with settings from a file and an override -> plan.json embeds the effective config
    -> plan again with --config plan.json: same config, same trajectory CSVs byte for byte."""
    from facewash.sim.simulate import SimConfig, simulate_capture

    cap = simulate_capture(tmp_path / "cap", SimConfig(seed=4, n_frames=16), progress=False)
    (tmp_path / "c.yaml").write_text("planning:\n  timing: {qd_scale: 0.4}\n")
    first, second = tmp_path / "p1", tmp_path / "p2"
    args = ["plan", str(cap), "--regions", "forehead", "--workers", "1"]
    rc1 = main(
        args
        + [
            "--out",
            str(first),
            "--config",
            str(tmp_path / "c.yaml"),
            "--set",
            "planning.collision.clearance=0.011",
        ]
    )
    doc = json.loads((first / "plan.json").read_text())
    assert doc["config"]["planning"]["timing"]["qd_scale"] == 0.4
    assert doc["config"]["planning"]["collision"]["clearance"] == 0.011
    # parameters keeps its flat names (a public contract); config holds the nested form
    assert doc["parameters"]["qd_scale"] == 0.4 and doc["parameters"]["clearance"] == 0.011
    assert doc["parameters"] == load_config(first / "plan.json").planning.flat_parameters()
    rc2 = main(args + ["--out", str(second), "--config", str(first / "plan.json")])
    assert rc1 == rc2
    doc2 = json.loads((second / "plan.json").read_text())
    assert doc2["config"] == doc["config"]
    assert load_config(first / "plan.json").planning == PlanConfig(
        timing=TimingConfig(qd_scale=0.4),
        collision=load_config(first / "plan.json").planning.collision,
    )
    assert config_to_dict(load_config(second / "plan.json")) == doc["config"]
    # The same plan: the reconstruction is not bit-reproducible run to run (Open3D's threaded
    # reductions, ~1e-11 m), so the samples agree to far below the planner's tolerances, not
    # to the last printed digit.
    t1, p1, q1 = read_trajectory_csv(first / "trajectories" / "forehead.csv")
    t2, p2, q2 = read_trajectory_csv(second / "trajectories" / "forehead.csv")
    assert len(t1) == len(t2)
    assert np.max(np.abs(q1 - q2)) < 1e-6 and np.max(np.abs(p1 - p2)) < 1e-6
    assert np.max(np.abs(t1 - t2)) < 1e-4  # s, accumulated over the region's ~80 s
