"""Plans are reproducible bit for bit: the trajectory CSVs of small synthetic heads against
hashes committed in ``tests/data/plan_hashes.json``.

The heads are MediaPipe's canonical face sampled deterministically (``planning_synthetic``) at
three head poses; each plans two regions with both methods, in one process. A change of the
planner that is meant to change plans updates the hashes in the same commit, and says why:

    .venv/bin/python tests/test_plan_identity.py --update

A refactor must leave them as they are (that is what this test is for).
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from pathlib import Path

import pytest

from facewash.io.plan_io import write_trajectory_csv
from facewash.models.cell_config import head_pose
from facewash.planning.config import PlanConfig
from facewash.planning.pipeline import plan_reconstruction

HASHES = Path(__file__).parent / "data" / "plan_hashes.json"
# name: (head pose x, y, z m, yaw, pitch deg; cloud points; seed; regions)
HEADS = {
    "front": ((0.52, 0.0, 0.37, 0.0, 0.0), 6000, 2, ("forehead", "nasal")),
    "yaw15": ((0.52, 0.03, 0.38, 15.0, 0.0), 6000, 5, ("left_lateral", "labial_mental")),
    "nod": ((0.49, 0.0, 0.37, 0.0, 10.0), 6000, 7, ("right_orbital", "left_infraorbital")),
}


def plan_hashes(head: str, tmp: Path) -> dict[str, str]:
    """SHA-256 of every trajectory CSV the planner writes for ``head`` ({method/region})."""
    sys.path.insert(0, str(Path(__file__).parent))
    from planning_synthetic import synthetic_recon

    from facewash.regions.pipeline import segment

    (x, y, z, yaw, pitch), n, seed, names = HEADS[head]
    recon = synthetic_recon(head_pose(x, y, z, math.radians(yaw), math.radians(pitch)), n, seed)
    regions = segment(recon)
    out: dict[str, str] = {}
    for method in ("ours", "paper"):
        res = plan_reconstruction(recon, regions, PlanConfig(), method, list(names), workers=1)
        for key, rp in res.regions.items():
            if rp.samples < 2:
                out[f"{method}/{key}"] = "no trajectory: " + "; ".join(rp.failures)
                continue
            path = write_trajectory_csv(tmp / f"{head}_{method}_{key}.csv", rp.t, rp.X_BT, rp.Q)
            out[f"{method}/{key}"] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


@pytest.mark.slow
@pytest.mark.parametrize("head", list(HEADS))
def test_plans_are_identical_to_the_committed_ones(head, tmp_path):
    expected = json.loads(HASHES.read_text())[head]
    got = plan_hashes(head, tmp_path)
    changed = sorted(k for k in expected if got.get(k) != expected[k])
    assert not changed and set(got) == set(expected), (
        f"{head}: the plans of {changed} changed. If that is intended, run "
        "'.venv/bin/python tests/test_plan_identity.py --update' and say why in the commit"
    )


if __name__ == "__main__":
    if sys.argv[1:] != ["--update"]:
        sys.exit("usage: test_plan_identity.py --update")
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        doc = {h: plan_hashes(h, Path(d)) for h in HEADS}
    HASHES.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    print(f"wrote {HASHES}")
