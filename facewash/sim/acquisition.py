"""Surround acquisition: three anchor camera poses and one joint-space path left -> front -> right.

Plain functions (numpy + the closed-form IK + a Drake clearance query); used by the simulator
and, unchanged, by the real acquisition on the arm.

Geometry (see ``shared/reference/cell_geometry.md``): the camera {C} looks at an aim point on
the face (``AcquisitionConfig.target_H``, in the head frame {H}) from ``distance`` metres. The
camera position is on a sphere about the aim point, parameterised in {H} by a yaw about y_H
(positive = towards the person's left, +x_H) and a pitch (positive = camera above the aim point,
looking down). Anchors: ``left`` (yaw +side_yaw, pitch side_pitch), ``front`` (yaw 0, pitch
front_pitch), ``right`` (yaw -side_yaw). Roll 0 keeps the image upright (image up = y_H); each
anchor may be rolled about the optical axis (the camera sits 75 mm off the flange axis, so the
roll moves the wrist and decides reachability), the roll varying linearly along the arc.
Upright views are preferred; MediaPipe Face Mesh finds the face at any roll.

The path follows the arc densely, solved with the closed-form IK in ONE configuration
(shoulder, elbow, wrist) for the whole arc, then re-timed to a constant joint-space speed (the
time of each step is set by its slowest joint relative to the joint speed limits), so joint 1
is not overdriven near the front shoulder singularity, with short start/stop ramps (the arm
starts and ends at rest). A turned head can put a side view out of reach: smaller side yaws
are then tried (``side_yaw_fallbacks``). Camera pose -> flange pose:
``X_BE = X_BC @ inv(X_EC)``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace

import numpy as np

from facewash.models.cell_config import CellConfig
from facewash.robot.kinematics import closest_to_seed, fk_flange, ik_flange
from facewash.robot.rm65 import QD_MAX
from facewash.robot.transforms import invert, is_rigid, look_at, make_pose, transform_points

__all__ = [
    "AcquisitionError",
    "AcquisitionConfig",
    "SurroundPath",
    "camera_pose_on_arc",
    "plan_anchor_poses",
    "plan_surround_path",
    "head_clearance",
]

ANCHORS = ("left", "front", "right")


class AcquisitionError(ValueError):
    """No reachable, collision-free surround path for this head pose (the message says why)."""


@dataclass(frozen=True)
class AcquisitionConfig:
    """Surround acquisition parameters. Lengths m, angles rad, times s.

    ``target_H``: aim point in {H} (default 4.5 cm in front of the head centre, between the
    face's centroid and the nose tip); ``distance``: camera to aim point; ``side_yaw``,
    ``side_pitch``, ``front_pitch``: anchor angles (see module doc); ``side_yaw_fallbacks``:
    smaller side yaws tried in turn when ``side_yaw`` admits no path; ``rolls``: candidate image
    rolls about the optical axis for each anchor (smaller |roll| preferred);
    ``max_attempts``: arcs tried per configuration; ``n_frames``/``fps``: the recorded
    frames; ``n_path_samples``: IK samples along the arc; ``speed_fraction``: the path's peak
    joint speed as a fraction of the RM65 limits, at most (the motion is slowed, never sped
    up, to honour it); ``ramp_time``: s to reach and to leave the cruise speed (the motion
    starts and ends at rest); ``min_clearance``: link/housing/camera-to-head clearance required;
    ``max_joint_step``: largest joint change between neighbouring path samples (continuity);
    ``ik_config``: force one (shoulder, elbow, wrist) configuration (None: best found).
    """

    target_H: tuple[float, float, float] = (0.0, 0.0, 0.045)
    distance: float = 0.34
    side_yaw: float = float(np.deg2rad(38.0))
    side_yaw_fallbacks: tuple[float, ...] = (float(np.deg2rad(32.0)), float(np.deg2rad(26.0)))
    side_pitch: float = float(np.deg2rad(8.0))
    front_pitch: float = float(np.deg2rad(20.0))
    rolls: tuple[float, ...] = tuple(
        float(np.deg2rad(a))
        for a in (0, 15, -15, 30, -30, 45, -45, 60, -60, 90, -90, 120, -120, 150, -150, 180)
    )
    max_attempts: int = 40
    n_frames: int = 60
    fps: float = 30.0
    n_path_samples: int = 121
    speed_fraction: float = 0.5
    ramp_time: float = 0.25
    min_clearance: float = 0.015
    max_joint_step: float = 0.2
    ik_config: tuple[int, int, int] | None = None

    def __post_init__(self) -> None:
        if not (0.15 <= self.distance <= 0.8):
            raise ValueError(f"AcquisitionConfig.distance={self.distance} m outside [0.15, 0.8]")
        if self.n_frames < 3:
            raise ValueError(f"AcquisitionConfig.n_frames={self.n_frames} must be >= 3")
        if self.fps <= 0:
            raise ValueError(f"AcquisitionConfig.fps={self.fps} must be positive")
        if self.n_path_samples < 9 or self.n_path_samples % 2 == 0:
            raise ValueError("AcquisitionConfig.n_path_samples must be odd and >= 9")
        if not (0 < self.speed_fraction <= 1):
            raise ValueError("AcquisitionConfig.speed_fraction must be in (0, 1]")
        if not (0 <= self.ramp_time <= 5):
            raise ValueError(f"AcquisitionConfig.ramp_time={self.ramp_time} s outside [0, 5]")


@dataclass
class SurroundPath:
    """A timed surround path.

    ``times`` (n,) s of the recorded frames; ``Q`` (n,6) rad joints at those times;
    ``anchor_index`` frame index of each anchor; ``X_BC`` (n,4,4) nominal camera poses
    (FK of ``Q`` with the planning ``X_EC``); ``knot_times``/``knot_Q``: the dense re-timed
    path (for a trajectory source); ``ik_config`` the configuration used; ``rolls`` the image
    roll of each anchor (rad); ``side_yaw`` the side-anchor yaw used (rad);
    ``min_clearance`` the smallest link-to-head clearance found (m); ``peak_speed`` (6,) rad/s.
    """

    times: np.ndarray
    Q: np.ndarray
    anchor_index: dict[str, int]
    X_BC: np.ndarray
    knot_times: np.ndarray
    knot_Q: np.ndarray
    ik_config: tuple[int, int, int]
    rolls: dict[str, float]
    min_clearance: float
    side_yaw: float = float(np.deg2rad(38.0))
    peak_speed: np.ndarray = field(default_factory=lambda: np.zeros(6))

    @property
    def duration(self) -> float:
        return float(self.times[-1])


def _rotz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return make_pose(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))


def camera_pose_on_arc(
    X_BH: np.ndarray, yaw: float, pitch: float, roll: float, config: AcquisitionConfig
) -> np.ndarray:
    """``X_BC`` of the camera at (yaw, pitch) rad about the aim point, rolled by ``roll`` rad.

    Yaw about y_H (positive: towards the person's left), pitch positive = looking down.
    """
    t_H = np.asarray(config.target_H, float)
    d_H = np.array([np.sin(yaw) * np.cos(pitch), np.sin(pitch), np.cos(yaw) * np.cos(pitch)])
    p_BC = transform_points(X_BH, (t_H + config.distance * d_H)[None])[0]
    p_BT = transform_points(X_BH, t_H[None])[0]
    return look_at(p_BC, p_BT, X_BH[:3, 1]) @ _rotz(roll)


def _arc_angles(s: np.ndarray, config: AcquisitionConfig) -> tuple[np.ndarray, np.ndarray]:
    """Yaw, pitch along the arc parameter s in [0,1] (0 left, 0.5 front, 1 right)."""
    yaw = config.side_yaw * (1.0 - 2.0 * s)
    pitch = config.side_pitch + (config.front_pitch - config.side_pitch) * np.sin(np.pi * s) ** 2
    return yaw, pitch


def plan_anchor_poses(
    X_BH: np.ndarray,
    cell_config: CellConfig | None = None,
    config: AcquisitionConfig | None = None,
    roll: float = 0.0,
) -> dict[str, np.ndarray]:
    """The three anchor camera poses ``{"left", "front", "right"} -> X_BC`` (4x4, {C} in {B}).

    ``X_BH``: head in base (4x4, m). ``roll`` rad about the optical axis (0 = upright image).
    """
    config = config or AcquisitionConfig()
    X_BH = _check_pose(X_BH, "X_BH")
    yaw, pitch = _arc_angles(np.array([0.0, 0.5, 1.0]), config)
    return {
        name: camera_pose_on_arc(X_BH, float(y), float(p), roll, config)
        for name, y, p in zip(ANCHORS, yaw, pitch, strict=True)
    }


def _check_pose(X: np.ndarray, name: str) -> np.ndarray:
    X = np.asarray(X, dtype=float)
    if X.shape != (4, 4) or not is_rigid(X):
        raise AcquisitionError(f"{name}: not a rigid 4x4 transform")
    return X


class _Clearance:
    """Link/housing/camera-to-head clearance of joint vectors (Drake distance queries)."""

    def __init__(self, cell_config: CellConfig) -> None:
        from facewash.models.cell import CLEARANCE_ROLES, build_cell

        self.cd = build_cell(cell_config, head_only=True)
        self.head = set(self.cd.cell.ids("head"))
        self.others = set(self.cd.cell.ids(*CLEARANCE_ROLES))

    def __call__(self, q: np.ndarray, max_distance: float = 0.5) -> float:
        self.cd.cell.set_q(self.cd.plant_context, q)
        qo = self.cd.query_object()
        best = max_distance
        for p in qo.ComputeSignedDistancePairwiseClosestPoints(max_distance):
            a, b = p.id_A, p.id_B
            if (a in self.head and b in self.others) or (b in self.head and a in self.others):
                best = min(best, float(p.distance))
        return best


def head_clearance(cell_config: CellConfig, Q: np.ndarray) -> np.ndarray:
    """Smallest clearance (m, capped at 0.5) between the head and the arm links, housing and
    camera for each joint vector in ``Q`` (n,6) rad. Negative = penetration."""
    c = _Clearance(cell_config)
    return np.array([c(q) for q in np.atleast_2d(Q)])


def _solve_arc(
    X_BE: np.ndarray, ik_config: tuple[int, int, int], max_step: float
) -> np.ndarray | None:
    """IK along the arc in one configuration, seeded by the previous sample; None if broken."""
    Q = np.empty((len(X_BE), 6))
    seed = None
    for i, X in enumerate(X_BE):
        sols = [s for s in ik_flange(X, q_seed=seed) if s.config == ik_config]
        if not sols:
            return None
        s = sols[0] if seed is None else closest_to_seed(sols, seed)
        if seed is None:
            # Start with the J6 turn nearest zero.
            s = min(sols, key=lambda z: abs(z.q[5]))
        Q[i] = s.q
        if seed is not None and np.max(np.abs(Q[i] - seed)) > max_step:
            return None
        seed = Q[i]
    return Q


def _arc_rolls(s: np.ndarray, rolls: tuple[float, float, float]) -> np.ndarray:
    """Roll along the arc: linear left -> front on s in [0, 0.5], front -> right on [0.5, 1]."""
    return np.interp(s, [0.0, 0.5, 1.0], rolls)


def plan_surround_path(
    X_BH: np.ndarray,
    cell_config: CellConfig | None = None,
    config: AcquisitionConfig | None = None,
    X_EC: np.ndarray | None = None,
    check_clearance: bool = True,
) -> SurroundPath:
    """Plan the surround acquisition for a head at ``X_BH`` (4x4, m).

    ``X_EC`` (default ``cell_config.camera.X_EC``) is the hand-eye transform used to turn
    camera poses into flange poses. For every IK configuration, anchor rolls reachable at all
    three anchors are combined in order of increasing total |roll| (then roll change); the
    first combination whose arc is continuous in that one configuration and whose sampled
    clearance (arm links/housing/camera vs. head, ``cell_config`` geometry) is at least
    ``min_clearance`` is that configuration's candidate. The candidate with the least roll,
    then the shortest joint path, wins. If no candidate exists at ``config.side_yaw``, the
    smaller ``side_yaw_fallbacks`` are tried in turn (a turned head puts one side view out
    of reach); ``SurroundPath.side_yaw`` says which was used. Raises ``AcquisitionError`` if
    none works.
    """
    config = config or AcquisitionConfig()
    cell_config = cell_config or CellConfig(X_BH=np.asarray(X_BH, float))
    X_BH = _check_pose(X_BH, "X_BH")
    X_EC = _check_pose(cell_config.camera.X_EC if X_EC is None else X_EC, "X_EC")
    clear = _Clearance(cell_config) if check_clearance else None
    yaws = [config.side_yaw] + [y for y in config.side_yaw_fallbacks if y < config.side_yaw]
    errors = []
    for side_yaw in yaws:
        try:
            return _plan_once(X_BH, replace(config, side_yaw=side_yaw), X_EC, clear)
        except AcquisitionError as e:
            errors.append(f"side yaw {np.rad2deg(side_yaw):.0f} deg: {e}")
    raise AcquisitionError(
        "plan_surround_path: no reachable collision-free surround path for the head at "
        f"p_BH={np.round(X_BH[:3, 3], 3).tolist()} ({' | '.join(errors)})"
    )


@dataclass
class _Candidate:
    """One continuous one-configuration arc: its uprightness cost (sum of |anchor roll|,
    rad), joint-time length (s at full joint speed), configuration, anchor rolls (rad), dense
    joints (n_path_samples, 6) rad and minimum head clearance (m; inf if not checked)."""

    cost: float
    length: float
    config: tuple[int, int, int]
    rolls: tuple[float, ...]
    Q: np.ndarray
    min_clearance: float


def _anchor_configs(
    X_BH: np.ndarray, config: AcquisitionConfig, X_CE: np.ndarray
) -> list[dict[float, set]]:
    """Per anchor (left, front, right), the IK configurations that reach it at each roll."""
    a_yaw, a_pitch = _arc_angles(np.array([0.0, 0.5, 1.0]), config)
    feasible: list[dict[float, set]] = []
    for y, p in zip(a_yaw, a_pitch, strict=True):
        feasible.append(
            {
                r: {
                    sol.config
                    for sol in ik_flange(
                        camera_pose_on_arc(X_BH, float(y), float(p), r, config) @ X_CE
                    )
                }
                for r in config.rolls
            }
        )
    return feasible


def _attempt_queue(
    configs: list[tuple[int, ...]],
    feasible: list[dict[float, set]],
    config: AcquisitionConfig,
    reasons: list[str],
) -> list[tuple]:
    """(cost, roll changes, configuration, anchor rolls) to try, most upright first then
    least rolling; configurations that miss an anchor at every roll go to ``reasons``."""
    queue = []
    for cfg in configs:
        per_anchor = [[r for r in config.rolls if cfg in f[r]] for f in feasible]
        if not all(per_anchor):
            missing = [n for n, lst in zip(ANCHORS, per_anchor, strict=True) if not lst]
            reasons.append(f"config {cfg}: anchor(s) {missing} unreachable at every roll")
            continue
        for rolls in itertools.product(*per_anchor):
            cost = round(sum(abs(r) for r in rolls), 6)
            queue.append((cost, abs(rolls[1] - rolls[0]) + abs(rolls[2] - rolls[1]), cfg, rolls))
    queue.sort(key=lambda z: (z[0], z[1]))
    return queue


def _try_arc(
    X_BE: np.ndarray,
    coarse: np.ndarray,
    cfg: tuple[int, int, int],
    rolls: tuple[float, ...],
    config: AcquisitionConfig,
    clear: _Clearance | None,
    reasons: list[str],
) -> tuple[np.ndarray, float] | None:
    """The joints of the flange poses ``X_BE`` along the arc in one configuration and their
    minimum head clearance (m) at the ``coarse`` samples, or None (too close: in ``reasons``)."""
    if _solve_arc(X_BE[coarse], cfg, 4 * config.max_joint_step) is None:
        return None  # cheap rejection on every 4th sample
    Q = _solve_arc(X_BE, cfg, config.max_joint_step)
    if Q is None:
        return None
    min_c = np.inf
    if clear is not None:
        min_c = min(clear(Q[i]) for i in coarse)
        if min_c < config.min_clearance:
            reasons.append(
                f"config {cfg}, rolls {np.round(np.rad2deg(rolls)).tolist()} deg: "
                f"clearance {min_c:.3f} m"
            )
            return None
    return Q, min_c


def _plan_once(
    X_BH: np.ndarray, config: AcquisitionConfig, X_EC: np.ndarray, clear: _Clearance | None
) -> SurroundPath:
    """One planning attempt at ``config.side_yaw`` (see :func:`plan_surround_path`)."""
    X_CE = invert(X_EC)
    s = np.linspace(0.0, 1.0, config.n_path_samples)
    yaw, pitch = _arc_angles(s, config)
    configs = (
        [tuple(config.ik_config)]
        if config.ik_config is not None
        else [(a, b, c) for a in (1, -1) for b in (1, -1) for c in (1, -1)]
    )
    # Which (roll, configuration) pairs reach each anchor at all, and the order to try them.
    reasons: list[str] = []
    queue = _attempt_queue(configs, _anchor_configs(X_BH, config, X_CE), config, reasons)
    # Solve the arc of each until the most upright ones are done.
    coarse = np.r_[np.arange(0, len(s), 4), len(s) - 1]
    candidates: list[_Candidate] = []
    tries: dict[tuple, int] = {}
    for cost, _, cfg, rolls in queue:
        if candidates and cost > candidates[0].cost:
            break  # only equally upright alternatives compete on path length
        if tries.get(cfg, 0) >= config.max_attempts:
            continue
        tries[cfg] = tries.get(cfg, 0) + 1
        roll_s = _arc_rolls(s, rolls)
        X_BE = np.array(
            [
                camera_pose_on_arc(X_BH, float(y), float(p), float(r), config) @ X_CE
                for y, p, r in zip(yaw, pitch, roll_s, strict=True)
            ]
        )
        arc = _try_arc(X_BE, coarse, cfg, rolls, config, clear, reasons)
        if arc is None:
            continue
        Q, min_c = arc
        length = float(np.sum(np.max(np.abs(np.diff(Q, axis=0)) / QD_MAX, axis=1)))
        candidates.append(_Candidate(cost, length, cfg, rolls, Q, min_c))
    if not candidates and queue:
        reasons.append(f"no continuous one-configuration arc in {sum(tries.values())} tries")
    if not candidates:
        raise AcquisitionError("; ".join(reasons[-3:]) or "no candidate")
    # The shortest of the most upright arcs, retimed.
    c = min(candidates, key=lambda c: (round(c.cost, 6), c.length))
    anchor_rolls = dict(zip(ANCHORS, c.rolls, strict=True))
    return _retime(c.Q, c.config, anchor_rolls, float(c.min_clearance), config, X_EC)


def _retime(
    Qd: np.ndarray,
    cfg: tuple[int, int, int],
    rolls: dict[str, float],
    min_c: float,
    config: AcquisitionConfig,
    X_EC: np.ndarray,
) -> SurroundPath:
    """Constant joint-space speed between smooth ramps.

    The path parameter sigma counts seconds at full speed: step k adds max_j |dq_j|/QD_MAX_j.
    sigma(t) has a trapezoidal rate profile: it rises linearly to ``v`` over ``ramp_time``,
    cruises, and falls back to 0 (so the arm starts and stops without a velocity jump), with
    ``v <= speed_fraction``; the duration is the nominal ``(n_frames - 1) / fps`` unless that
    would be faster.
    """
    dq = np.abs(np.diff(Qd, axis=0))
    w = np.maximum(np.max(dq / QD_MAX, axis=1), 1e-9)  # s per step at full speed
    L = float(w.sum())
    tr = min(config.ramp_time, L / config.speed_fraction)
    T = max((config.n_frames - 1) / config.fps, L / config.speed_fraction + tr)
    v = L / (T - tr)
    sig = np.r_[0.0, np.cumsum(w)]
    s_a = v * tr / 2.0

    def t_of(sg: np.ndarray) -> np.ndarray:
        sg = np.clip(sg, 0.0, L)
        up = np.sqrt(2.0 * tr * np.maximum(sg, 0.0) / v) if tr > 0 else sg / v
        down = T - (np.sqrt(2.0 * tr * np.maximum(L - sg, 0.0) / v) if tr > 0 else (L - sg) / v)
        return np.where(sg <= s_a, up, np.where(sg >= L - s_a, down, sg / v + tr / 2.0))

    knot_t = t_of(sig)
    knot_t[0], knot_t[-1] = 0.0, T
    mid = (len(Qd) - 1) // 2  # the front anchor sample (s = 0.5)
    t_front = float(knot_t[mid])
    n = config.n_frames
    n1 = int(np.clip(round((n - 1) * t_front / T), 1, n - 2))
    # Frames uniform in time on each side of the front anchor (which gets a frame exactly).
    times = np.r_[np.linspace(0.0, t_front, n1 + 1), np.linspace(t_front, T, n - n1)[1:]]
    Q = np.column_stack([np.interp(times, knot_t, Qd[:, j]) for j in range(6)])
    X_BC = np.array([fk_flange(q) @ X_EC for q in Q])
    speed = np.max(np.abs(np.diff(Qd, axis=0)) / np.diff(knot_t)[:, None], axis=0)
    return SurroundPath(
        times=times,
        Q=Q,
        anchor_index={"left": 0, "front": n1, "right": n - 1},
        X_BC=X_BC,
        knot_times=knot_t,
        knot_Q=Qd,
        ik_config=cfg,
        rolls=rolls,
        min_clearance=min_c,
        side_yaw=config.side_yaw,
        peak_speed=speed,
    )
