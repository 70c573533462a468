"""Shared by the hardware tests: every ArmSimServer a test starts has its session log checked
against the documented protocol rules (facewash.hardware.protocol_rules) at teardown, and a
head cloud clear of the test paths for the plans the tests write.

Use ``from hw_rules import arm_sim_rules  # noqa: F401`` (an autouse fixture). A test that
breaks a rule on purpose says which with ``@pytest.mark.protocol_violations("substring", ...)``:
then exactly those kinds must be found (each substring at least once, nothing else).
"""

from __future__ import annotations

import numpy as np
import pytest

from facewash.hardware.arm_sim import ArmSimServer
from facewash.hardware.protocol_rules import RuleLimits, check_session


@pytest.fixture(autouse=True)
def arm_sim_rules(request, monkeypatch):
    made: list[ArmSimServer] = []
    init = ArmSimServer.__init__

    def recording_init(self, *a, **kw) -> None:
        init(self, *a, **kw)
        made.append(self)

    monkeypatch.setattr(ArmSimServer, "__init__", recording_init)
    yield made
    marker = request.node.get_closest_marker("protocol_violations")
    expected = tuple(marker.args) if marker else ()
    for server in made:
        cfg = server.config
        # the simulator runs in the test's process: its receive times carry the GIL's 5 ms
        # switch interval (twice, under load), the client's own send times do not
        limits = RuleLimits(
            generation=cfg.generation, canfd_period=cfg.canfd_period, tolerance=0.010
        )
        rep = check_session(list(server.log.events), limits)
        unexpected = [v for v in rep.violations if not any(e in v for e in expected)]
        assert not unexpected, rep.text()
        for e in expected:
            assert any(e in v for v in rep.violations), f"expected a '{e}' violation"


def far_head_cloud(n: int = 3000, centre=(0.45, 0.0, 0.35)) -> np.ndarray:
    """Points (n,3, m, {B}) on a head-sized ellipsoid behind the arm's base (the test paths
    reach towards -x): a face cloud the plans' clearances are re-verified against."""
    u = np.random.default_rng(0).normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u * np.array([0.08, 0.1, 0.12]) + np.asarray(centre)
