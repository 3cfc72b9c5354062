"""The control benchmarks behind ``i2snake bench`` (Figs. 6 and 8 of the paper), pure core.

Configuration: ``scenes/bench_ik.yaml`` (:class:`BenchConfig`); the operating-room geometry
comes from the ``placement:`` section of its ``scene`` through
:func:`~i2snake.config.placement.load_placement`.  Timing uses a clock passed in by the caller
(the CLI passes ``time.perf_counter``), so nothing here reads a clock by itself.

**IK (Fig. 6).**  Every method starts from the same converged pose and makes one iteration per
sample of its tip solve (the dual step: one virtual-chain iteration, then step (ii) solves the
iiwa to ``T_vir,p`` — at most ``arm_iterations``, converged after two); no damping is active and
no velocity limit binds on the built-in trajectories; the errors are measured on the real
14-DOF chain.  With feedback every sample, the error is the one-step linearisation error,
O(step²), so it grows where the snake retroflexes (the screw's last samples) and falls 3600×
from 100 to 6000 samples.  Beside the errors each case reports ``shaft_pivot_max_rad``, how far
the shaft turned about the RCM: the dual step with the prismatic virtual joint only (the
paper's choice: the approach angle must not change) never turns it; the whole-chain baselines
turn it by 2.7° on the line and 5.3° on the screw, a freedom the dual step forgoes.  That
freedom is why the baselines' *max* tip error on the screw is ~3 % below the dual step's (the
dual step's mean tip error and its RCM error are lower).  ``rcm_2d_orth_cart_fixed_approach``
(not in the paper) is Locke & Patel's solve with the snake base's orientation also held — the
dual step's own constraint, so the whole chain has the same 8 DOF for the tip — and shows it:
it never turns the shaft, and its max tip error on the screw is within 0.2 % of the dual
step's (93.87 against 94.08 µm at 100 samples; its RCM error 0.53 µm against 3e-10), while the
dual step with all four virtual base joints enabled (so it may pivot too) gets within 0.4 %
of the baselines.
``ik.dual_step.insertion_length`` (1 m: the paper's unweighted ``J†``) is the metric of the
dual step's least-norm solve.  The characteristic length that makes the virtual chain's
Jacobian best conditioned (Angeles' dimensionally homogeneous Jacobian) is 0.16–0.22 m along
these trajectories; 0.2 m gives 93.66 µm on the screw at 100 samples.  Only 0.02 m to
somewhat under 0.1 m takes the screw's max tip error below the baselines' (0.05 m with
``virtual.mu0`` scaled to 5e-6 to keep the damping where it was: 90.01 µm at 100 samples,
0.02521 µm at 6000), and it costs the near-limit screw, where the insertion must take up what the sections
cannot: the JLM's max tip error 0.136 → 0.168 mm at 100 samples, its limit margin 2.0° →
1.1° (with ``mu0`` left at 1e-4 the damping starts early there: 1.79 mm).
``rcm_2d_orth_pri_cart_sec_projected`` is the task-priority baseline in its simpler projected
form (:mod:`.baselines`): with one iteration per sample it lags the trajectory by millimetres
(4.6 mm on the line, 42 mm on the screw at 100 samples), the paper's "slow convergence" of RCM
2D Orth Pri Cart Sec, while its RCM error stays that of the exact form.
``dual_step_one_arm_iteration`` shows what the solved step (ii) is worth: with one iiwa
iteration per sample the arm's own one-step residual (~0.5 µm at 100 samples) adds to the tip
and RCM errors, which decides the line, whose virtual-chain residual is only 0.04 µm.

The ``near_limit`` trajectory (optional in the YAML) drives the snake's sections towards their
limits and is run with :data:`JLM_METHODS` only: the joint-limit Jacobian modification against
plain DLS (smallest limit margin, samples with a coordinate clamped on a limit, violations).
"""

from __future__ import annotations

import csv
import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from i2snake.config.placement import Placement, Rcm, load_placement
from i2snake.config.platform import Platform, load_platform
from i2snake.config.schema import from_dict, load_yaml, param
from i2snake.control.admittance import Admittance, AdmittanceParams
from i2snake.control.baselines import BaselineParams, WholeChainRcmIK
from i2snake.control.dls import DlsParams
from i2snake.control.dual_step import DualStepIK, DualStepParams, virtual_joint_problems
from i2snake.control.jlm import JlmParams, limit_margin
from i2snake.control.nullspace import ArmIK, CollisionPrevention, elbow_force_map, immobile_joints
from i2snake.control.rcm import INSERTION_MAX
from i2snake.errors import ConfigError, InvalidInput, NameNotFound
from i2snake.model.iiwa import ArmModel, PlatformModel, pose_matrix
from i2snake.model.snake import SnakeModel
from i2snake.resources import scenes_dir

Clock = Callable[[], float]
IK_METHODS = (
    "dual_step",
    "dual_step_plain_dls",
    "dual_step_one_arm_iteration",
    "rcm_2d_orth_cart",
    "rcm_2d_orth_cart_fixed_approach",
    "rcm_2d_orth_pri_cart_sec",
    "rcm_2d_orth_pri_cart_sec_projected",
)
"""``dual_step_plain_dls`` is the dual step with plain DLS instead of the JLM on the snake;
``dual_step_one_arm_iteration`` the dual step with step (ii) cut to a single iiwa iteration
per sample (``dual_step`` solves the iiwa to ``T_vir,p``, as the paper's step (ii) states, up
to ``arm_iterations``), so that every solve of every method gets exactly one iteration."""
JLM_METHODS = ("dual_step", "dual_step_plain_dls")
"""The methods run on the near-limit trajectory: the JLM against plain DLS."""
CLAMP_TOL = 1e-12
"""[rad] a snake coordinate this close to a limit counts as clamped on it."""

Profile = tuple[tuple[float, float], ...]


#: the longest force profile of a benchmark [s] (Fig. 8 shows seconds)
PROFILE_MAX_S = 600.0


def _profile_problems(key: str, prof: Profile) -> list[tuple[str, str]]:
    t = [p[0] for p in prof]
    if len(t) < 2 or any(b < a for a, b in itertools.pairwise(t)) or t[0] != 0.0:
        return [(key, "expected ≥ 2 [t, value] pairs with t starting at 0 and non-decreasing")]
    if not t[-1] > 0.0:
        return [(key, "the profile lasts 0 s: its last t must be > 0")]
    if t[-1] > PROFILE_MAX_S:  # hours of 50 µs steps, with no progress to show for them
        return [(key, f"the profile lasts {t[-1]:g} s: at most {PROFILE_MAX_S:g} s")]
    return []


@dataclass(frozen=True, kw_only=True)
class LineSpec:
    """A straight line of the tip from the home pose, in the RCM frame."""

    displacement: tuple[float, float, float] = param(unit="m")
    rotation: tuple[float, float, float] = param((0.0, 0.0, 0.0), unit="rad")


@dataclass(frozen=True, kw_only=True)
class ScrewSpec:
    """A screw while retroflexing, from the home pose (see ``scenes/bench_ik.yaml``)."""

    advance: float = param(unit="m")
    turns: float = param(1.0)
    bend: float = param(unit="rad", ge=0.0, lt=math.pi)


@dataclass(frozen=True, kw_only=True)
class NearLimitSpec:
    """A screw driving the snake's sections towards their limits (the JLM comparison).

    As :class:`ScrewSpec`, but each section (proximal, middle, distal) bends to its own final
    angle ``section_bend`` [rad] instead of a third of ``bend``.
    """

    advance: float = param(unit="m")
    turns: float = param(0.5)
    section_bend: tuple[float, float, float] = param(unit="rad")


@dataclass(frozen=True, kw_only=True)
class DualStepSpec:
    virtual_joints: tuple[str, ...] = ("insertion",)
    arm_iterations: int = param(4, ge=1)
    virtual: DlsParams = field(default_factory=lambda: DlsParams(mu0=1e-4))
    arm: DlsParams = field(default_factory=DlsParams)
    jlm: JlmParams = field(default_factory=JlmParams)
    insertion_length: float = param(
        1.0, ge=1e-3, le=10.0, unit="m", doc="DualStepParams.insertion_length (1: the paper's J†)"
    )

    def _problems(self) -> list[tuple[str, str]]:
        # the IK's own check, named by the file's key (it was raised when the bench ran)
        return virtual_joint_problems(self.virtual_joints, self.insertion_length)


@dataclass(frozen=True, kw_only=True)
class BaselineSpec:
    dls: DlsParams = field(default_factory=lambda: DlsParams(mu0=1e-5))


@dataclass(frozen=True, kw_only=True)
class IkBench:
    samples: tuple[int, ...] = param((100, 6000), ge=1)
    duration: float = param(10.0, gt=0.0, unit="s")
    line: LineSpec
    screw: ScrewSpec
    near_limit: NearLimitSpec | None = None  # run with JLM_METHODS only
    dual_step: DualStepSpec = field(default_factory=DualStepSpec)
    baselines: BaselineSpec = field(default_factory=BaselineSpec)

    def _problems(self) -> list[tuple[str, str]]:
        if not self.samples:
            return [("samples", "expected at least one sample count")]
        return []


@dataclass(frozen=True, kw_only=True)
class NullspaceBench:
    dt: float = param(0.001, gt=0.0, unit="s")
    gain: float = param(
        0.3,
        unit="rad/(s·N)",
        gt=0.0,
        doc="k of Eq. 16; > 0, as the runtime's teleop.nullspace_gain: T_fm is the direction "
        "the elbow moves, so a negative k drives the elbow against the push and 0 not at all",
    )
    joint: str = "lbr_iiwa_joint_3"
    corrections: int = param(1, ge=0)
    profile: Profile = ((0.0, 0.0), (1.0, 0.0))

    def _problems(self) -> list[tuple[str, str]]:
        problems = _profile_problems("profile", self.profile)
        if not problems and self.profile[-1][0] < self.dt:
            problems.append(
                (
                    "profile",
                    f"the profile lasts {self.profile[-1][0]} s, less than dt = {self.dt} s",
                )
            )
        return problems


@dataclass(frozen=True, kw_only=True)
class AdmittanceBench:
    axis: int = param(0, ge=0, le=2)
    profile: Profile = ((0.0, 0.0), (1.0, 0.0))

    def _problems(self) -> list[tuple[str, str]]:
        return _profile_problems("profile", self.profile)


@dataclass(frozen=True, kw_only=True)
class RatesBench:
    iterations: int = param(20000, ge=1)
    repeats: int = param(3, ge=1)


@dataclass(frozen=True, kw_only=True)
class BenchConfig:
    """``scenes/bench_ik.yaml``."""

    scene: str = "ent"
    ik: IkBench
    nullspace: NullspaceBench = field(default_factory=NullspaceBench)
    admittance: AdmittanceBench = field(default_factory=AdmittanceBench)
    rates: RatesBench = field(default_factory=RatesBench)
    source: str = ""


def load_bench_config(path: str | Path | None = None) -> BenchConfig:
    """Load and validate the benchmark configuration (default: the shipped one)."""
    path = Path(path) if path is not None else scenes_dir() / "bench_ik.yaml"
    data = load_yaml(path)
    if isinstance(data, dict):
        data = {**data, "source": str(path)}
    return from_dict(BenchConfig, data, source=str(path))


# -- geometry ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class BenchSetup:
    """Models and placement shared by the benchmarks."""

    platform: Platform
    placement: Placement
    T_world_arm_base: np.ndarray
    T_world_rcm: np.ndarray
    arm: ArmModel
    snake: SnakeModel
    platform_model: PlatformModel

    @property
    def q_arm_home(self) -> np.ndarray:
        return np.array(self.placement.arm_home)

    @property
    def q_snake_home(self) -> np.ndarray:
        return np.array(self.placement.snake_home)

    def home_tip_pose(self) -> np.ndarray:
        """The tip at the home pose, from the real chain (world, 4×4)."""
        q = np.concatenate([self.q_arm_home, self.q_snake_home])
        return self.T_world_arm_base @ self.platform_model.frame_pose(q, "snake_tip")


def make_setup(
    cfg: BenchConfig,
    platform: Platform | None = None,
    rcm_point: tuple | None = None,
    rcm_normal: tuple | None = None,
) -> BenchSetup:
    """Build the models; ``rcm_point``/``rcm_normal`` override the scene's RCM."""
    platform = platform or load_platform()
    placement = load_placement(cfg.scene)
    rcm = placement.rcm
    if rcm_point is not None or rcm_normal is not None:
        normal = np.array(rcm_normal if rcm_normal is not None else rcm.normal, dtype=float)
        up = np.array(rcm.up, dtype=float)
        n_len = float(np.linalg.norm(normal))
        if n_len > 0 and abs(up @ normal) > 0.99 * n_len * float(np.linalg.norm(up)):
            # the scene's 'up' along the given normal (a vertical insertion): the RCM frame's
            # roll about the normal does not matter to the benchmark, any other axis will do
            up = np.eye(3)[int(np.argmin(np.abs(normal)))]
        data = {
            "point": list(rcm_point if rcm_point is not None else rcm.point),
            "normal": normal.tolist(),
            "up": up.tolist(),
        }
        rcm = from_dict(Rcm, data, source="--rcm/--normal")
    arm = ArmModel(platform)
    return BenchSetup(
        platform,
        placement,
        pose_matrix(placement.arm_base),
        rcm.frame(),
        arm,
        SnakeModel(platform.snake),
        PlatformModel(platform),
    )


def line_trajectory(setup: BenchSetup, spec: LineSpec, samples: int) -> np.ndarray:
    """``samples + 1`` desired tip poses (world) along the line, from the home tip pose."""
    T0 = setup.home_tip_pose()
    R_rcm = setup.T_world_rcm[:3, :3]
    d = R_rcm @ np.asarray(spec.displacement)
    r = R_rcm @ np.asarray(spec.rotation)
    out = np.empty((samples + 1, 4, 4))
    for k, s in enumerate(np.linspace(0.0, 1.0, samples + 1)):
        T = np.eye(4)
        T[:3, :3] = pin.exp3(s * r) @ T0[:3, :3]
        T[:3, 3] = T0[:3, 3] + s * d
        out[k] = T
    return out


def _section_bends(spec: ScrewSpec | NearLimitSpec) -> tuple[float, float, float]:
    if isinstance(spec, NearLimitSpec):
        return spec.section_bend
    return (spec.bend / 3.0,) * 3


def screw_joint_path(
    setup: BenchSetup, spec: ScrewSpec | NearLimitSpec, s: float
) -> tuple[float, np.ndarray]:
    """Insertion [m] and snake coordinates of the screw at ``s ∈ [0, 1]``."""
    phi = 2.0 * math.pi * spec.turns * s
    q = setup.q_snake_home.copy()
    for sec, bend in enumerate(_section_bends(spec)):
        b = bend * s
        q[1 + 2 * sec] += b * math.cos(phi)
        q[2 + 2 * sec] += b * math.sin(phi)
    return setup.placement.insertion_home + spec.advance * s, q


def screw_trajectory(
    setup: BenchSetup, spec: ScrewSpec | NearLimitSpec, samples: int
) -> np.ndarray:
    """``samples + 1`` desired tip poses (world) of the screw while retroflexing."""
    T0 = setup.home_tip_pose()
    for i in range(3):  # the joint path itself must stay within the limits of both planes
        lo, hi = setup.snake.lower[1 + 2 * i : 3 + 2 * i], setup.snake.upper[1 + 2 * i : 3 + 2 * i]
        b = abs(_section_bends(spec)[i])
        if b >= min(hi.min(), -lo.max()):
            raise InvalidInput(
                f"the screw's section {i + 1} bend {b:.3f} rad is not within the snake's limits"
            )
    out = np.empty((samples + 1, 4, 4))
    Tz = np.eye(4)
    for k, s in enumerate(np.linspace(0.0, 1.0, samples + 1)):
        d, q = screw_joint_path(setup, spec, float(s))
        Tz[2, 3] = d
        out[k] = setup.T_world_rcm @ Tz @ setup.snake.frame_pose(q, "tip")
    # the home pose is the real chain's (the placement holds it to rounding)
    out[0] = T0
    return out


def ik_runs(setup: BenchSetup, cfg: IkBench, samples: int) -> list[tuple[str, np.ndarray]]:
    """The built-in trajectories at ``samples`` samples: ``[(name, poses)]`` — the line, the
    screw and, if configured, the near-limit screw (run with :data:`JLM_METHODS` only)."""
    runs = [
        ("line", line_trajectory(setup, cfg.line, samples)),
        ("screw", screw_trajectory(setup, cfg.screw, samples)),
    ]
    if cfg.near_limit is not None:
        runs.append(("near_limit", screw_trajectory(setup, cfg.near_limit, samples)))
    return runs


def methods_for(name: str, methods: list[str] | tuple[str, ...]) -> list[str]:
    """The methods run on trajectory ``name``: all of ``methods`` but on the near-limit one,
    where only the JLM comparison (:data:`JLM_METHODS`) is run."""
    if name == "near_limit":
        return [m for m in methods if m in JLM_METHODS]
    return list(methods)


def tip_axis_turn(poses: np.ndarray, T_world_rcm: np.ndarray) -> float:
    """Largest angle between a pose's z axis and the insertion axis [rad] (retroflexion)."""
    c = poses[:, :3, 2] @ T_world_rcm[:3, 2]
    return float(np.max(np.arccos(np.clip(c, -1.0, 1.0))))


def resample(poses: np.ndarray, samples: int) -> np.ndarray:
    """``samples + 1`` poses evenly spaced in the index of ``poses`` (linear positions, slerp
    orientations between neighbours)."""
    if samples < 1 or len(poses) < 2:
        raise InvalidInput("resampling needs ≥ 2 poses and ≥ 1 sample")
    out = np.empty((samples + 1, 4, 4))
    for k, u in enumerate(np.linspace(0.0, len(poses) - 1.0, samples + 1)):
        i = min(int(u), len(poses) - 2)
        f = u - i
        A, B = poses[i], poses[i + 1]
        T = np.eye(4)
        T[:3, 3] = (1 - f) * A[:3, 3] + f * B[:3, 3]
        T[:3, :3] = A[:3, :3] @ pin.exp3(f * pin.log3(A[:3, :3].T @ B[:3, :3]))
        out[k] = T
    return out


CSV_HEADER = ("x", "y", "z", "qx", "qy", "qz", "qw")


def read_trajectory_csv(path: str | Path) -> np.ndarray:
    """Desired tip poses from a CSV with header ``x,y,z,qx,qy,qz,qw`` (m, world frame).

    Any malformed line raises a one-line :class:`ConfigError` naming the file and the line.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark (Excel's UTF-8 CSV)
    except OSError as exc:
        raise ConfigError(str(path), "", f"cannot be read ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(
            str(path), "", f"cannot be read: not UTF-8 text (byte {exc.start})"
        ) from None
    rows = list(csv.reader(text.splitlines()))
    if not rows or tuple(c.strip() for c in rows[0]) != CSV_HEADER:
        raise ConfigError(str(path), "line 1", f"expected the header {','.join(CSV_HEADER)}")
    poses = []
    for no, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        try:
            v = [float(c) for c in row]
        except ValueError:
            raise ConfigError(
                str(path), f"line {no}", "expected 7 numbers x,y,z,qx,qy,qz,qw"
            ) from None
        if len(v) != 7 or not all(math.isfinite(x) for x in v):
            raise ConfigError(
                str(path), f"line {no}", "expected 7 finite numbers x,y,z,qx,qy,qz,qw"
            )
        qn = math.sqrt(sum(x * x for x in v[3:]))
        if abs(qn - 1.0) > 1e-3:  # as the master scripts: a scaled one is a wrong column
            raise ConfigError(
                str(path), f"line {no}", f"expected a unit quaternion, got one of norm {qn:.6g}"
            )
        qx, qy, qz, qw = (x / qn for x in v[3:])
        T = np.eye(4)
        T[:3, :3] = pin.Quaternion(qw, qx, qy, qz).toRotationMatrix()
        T[:3, 3] = v[:3]
        poses.append(T)
    if len(poses) < 2:
        raise ConfigError(str(path), "", "expected at least 2 poses")
    return np.array(poses)


def write_trajectory_csv(path: str | Path, poses: np.ndarray) -> None:
    """Write poses as ``x,y,z,qx,qy,qz,qw`` rows (full precision)."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(CSV_HEADER)
        for T in poses:
            q = pin.Quaternion(T[:3, :3]).coeffs()  # x, y, z, w
            w.writerow([repr(float(x)) for x in (*T[:3, 3], *q)])


# -- IK (Fig. 6) ------------------------------------------------------------------------------
@dataclass
class IkCase:
    """One method on one trajectory: errors per sample and their summary."""

    trajectory: str
    samples: int
    method: str
    tip_error: np.ndarray
    orientation_error: np.ndarray
    rcm_error: np.ndarray
    snake_margin: np.ndarray
    seconds: float
    shaft_pivot: np.ndarray | None = None
    q: np.ndarray | None = None

    def summary(self) -> dict:
        return {
            "trajectory": self.trajectory,
            "samples": self.samples,
            "method": self.method,
            "tip_error_max_m": float(self.tip_error.max()),
            "tip_error_mean_m": float(self.tip_error.mean()),
            "orientation_error_max_rad": float(self.orientation_error.max()),
            "rcm_error_max_m": float(self.rcm_error.max()),
            "rcm_error_mean_m": float(self.rcm_error.mean()),
            "snake_limit_margin_min_rad": float(self.snake_margin.min()),
            # samples after which a snake coordinate sits on a limit (the limited step stopped
            # it there), and samples with one outside its limits (never, by construction)
            "snake_limit_clamped_samples": int(np.sum(np.abs(self.snake_margin) <= CLAMP_TOL)),
            "snake_limit_violations": int(np.sum(self.snake_margin < -CLAMP_TOL)),
            "shaft_pivot_max_rad": float(self.shaft_pivot.max())
            if self.shaft_pivot is not None
            else 0.0,
            "seconds_per_sample": self.seconds / self.samples,
        }


def _dual_step(
    setup: BenchSetup,
    spec: DualStepSpec,
    dt: float | None,
    jlm: bool,
    arm_iterations: int | None = None,
) -> DualStepIK:
    p = DualStepParams(
        virtual_joints=spec.virtual_joints,
        virtual=spec.virtual,
        arm=spec.arm,
        jlm=JlmParams(enabled=jlm, power=spec.jlm.power, h_min=spec.jlm.h_min),
        arm_iterations=spec.arm_iterations if arm_iterations is None else arm_iterations,
        dt=dt,
        insertion_length=spec.insertion_length,
    )
    return DualStepIK(
        setup.platform, setup.T_world_arm_base, setup.T_world_rcm, p, setup.arm, setup.snake
    )


def start_state(setup: BenchSetup, cfg: IkBench, T_first: np.ndarray):
    """The common start of every method: the home pose, converged onto the first pose."""
    ik = _dual_step(setup, cfg.dual_step, None, True)
    st = ik.initial_state(setup.q_arm_home, setup.q_snake_home)
    st, ok, _ = ik.solve(st, T_first, tol=1e-12, max_iterations=500)
    if not ok:
        p = ", ".join(f"{v:.3f}" for v in setup.T_world_rcm[:3, 3])
        raise InvalidInput(
            "the trajectory's first pose cannot be reached from the home pose with the RCM "
            f"at ({p}) m"
        )
    return st


def check_reach(poses: np.ndarray, setup: BenchSetup, source: str) -> None:
    """Refuse a trajectory with a pose no configuration can reach: farther from the RCM than
    the snake's length plus the virtual insertion's reach (a typo, a unit in mm)."""
    reach = setup.snake.cfg.straight_length + INSERTION_MAX
    d = np.linalg.norm(poses[:, :3, 3] - setup.T_world_rcm[:3, 3], axis=1)
    k = int(np.argmax(d))
    if d[k] > reach:
        raise InvalidInput(
            f"{source}: pose {k + 1} is {d[k]:.3f} m from the RCM, beyond the snake's reach "
            f"({reach:.3f} m)"
        )


def run_ik_case(
    setup: BenchSetup,
    cfg: IkBench,
    name: str,
    poses: np.ndarray,
    method: str,
    clock: Clock | None = None,
) -> IkCase:
    """Track ``poses`` (``N + 1`` world tip poses; ``poses[0]`` the start) with one call of
    ``method``'s iteration per sample, and measure the real chain after each."""
    if method not in IK_METHODS:
        raise NameNotFound("IK method", method, IK_METHODS)
    n = len(poses) - 1
    dt = cfg.duration / n
    st = start_state(setup, cfg, poses[0])
    pm, p_rcm = setup.platform_model, setup.T_world_rcm[:3, 3]
    T_base_world = np.linalg.inv(setup.T_world_arm_base)
    p_rcm_base = T_base_world[:3, :3] @ p_rcm + T_base_world[:3, 3]
    tip_e, ori_e, rcm_e, marg, pivot = (np.empty(n) for _ in range(5))
    Q = np.empty((n, 14))
    z0 = (setup.T_world_arm_base @ pm.frame_pose(st.q, "snake_base"))[:3, 2]
    elapsed = 0.0
    if method.startswith("dual_step"):
        one = method == "dual_step_one_arm_iteration"
        ik = _dual_step(
            setup, cfg.dual_step, dt, method != "dual_step_plain_dls", 1 if one else None
        )
        solver, state = (lambda s, T: ik.step(s, T)), st
        to_q = lambda s: s.q  # noqa: E731
    else:
        bl = WholeChainRcmIK(
            pm,
            setup.T_world_arm_base,
            setup.T_world_rcm,
            method,  # type: ignore[arg-type]
            BaselineParams(dls=cfg.baselines.dls, dt=dt),
        )
        solver, state = bl.step, st.q
        to_q = lambda s: s  # noqa: E731
    from i2snake.control.rcm import rcm_distance

    for k in range(n):
        T_d = poses[k + 1]
        t0 = clock() if clock else 0.0
        state = solver(state, T_d)
        if clock:
            elapsed += clock() - t0
        q = to_q(state)
        T_tip = setup.T_world_arm_base @ pm.frame_pose(q, "snake_tip")
        tip_e[k] = np.linalg.norm(T_tip[:3, 3] - T_d[:3, 3])
        ori_e[k] = np.linalg.norm(pin.log3(T_d[:3, :3] @ T_tip[:3, :3].T))
        T_sb = pm.frame_pose(q, "snake_base")
        rcm_e[k] = rcm_distance(T_sb, p_rcm_base)
        marg[k] = limit_margin(q[7:], setup.snake.lower, setup.snake.upper)
        # how far the shaft has turned about the RCM (the approach angle; 0 for the dual step
        # with the prismatic virtual joint only)
        z = setup.T_world_arm_base[:3, :3] @ T_sb[:3, 2]
        pivot[k] = math.atan2(float(np.linalg.norm(np.cross(z0, z))), float(z0 @ z))
        Q[k] = q
    return IkCase(name, n, method, tip_e, ori_e, rcm_e, marg, elapsed, pivot, Q)


def jlm_comparison(cases: list[IkCase]) -> list[dict]:
    """The JLM against plain DLS on the near-limit trajectory, one entry per sample count:
    ``{"trajectory", "samples", "dual_step": summary, "dual_step_plain_dls": summary}``."""
    by_key: dict[int, dict[str, dict]] = {}
    for c in cases:
        if c.trajectory == "near_limit" and c.method in JLM_METHODS:
            by_key.setdefault(c.samples, {})[c.method] = c.summary()
    return [
        {"trajectory": "near_limit", "samples": n, **d}
        for n, d in sorted(by_key.items())
        if set(d) == set(JLM_METHODS)
    ]


# -- null space (Figs. 8b–d) ------------------------------------------------------------------
def _interp(profile: Profile, t: float) -> float:
    ts = [p[0] for p in profile]
    vs = [p[1] for p in profile]
    return float(np.interp(t, ts, vs))


def run_nullspace(setup: BenchSetup, cfg: NullspaceBench) -> dict:
    """The collision-prevention mode from the home pose; returns the summary and the series."""
    ik = ArmIK(setup.arm, "snake_base", dt=cfg.dt)
    q = setup.q_arm_home.copy()
    j = setup.arm.joint_names.index(cfg.joint) if cfg.joint in setup.arm.joint_names else None
    if j is None:
        raise NameNotFound("arm joint", cfg.joint, setup.arm.joint_names)
    T_fm = elbow_force_map(ik, q, j)
    direction = T_fm.reshape(3)
    cp = CollisionPrevention(ik, T_fm, cfg.gain, cfg.joint, cfg.corrections)
    cp.start(q)
    T_ref = cp.T_ref
    e0 = setup.arm.elbow_position(q)
    duration = cfg.profile[-1][0]
    steps = round(duration / cfg.dt)
    t = np.arange(1, steps + 1) * cfg.dt
    Q = np.empty((steps, 7))
    drift = np.empty(steps)
    ori = np.empty(steps)
    elbow = np.empty(steps)
    for k in range(steps):
        F = _interp(cfg.profile, float(t[k])) * direction
        q = cp.step(q, F, cfg.dt)
        T = ik.pose(q)
        Q[k], drift[k] = q, np.linalg.norm(T[:3, 3] - T_ref[:3, 3])
        ori[k] = np.linalg.norm(pin.log3(T_ref[:3, :3] @ T[:3, :3].T))
        elbow[k] = np.linalg.norm(setup.arm.elbow_position(q) - e0)
    N0 = ik.projector(setup.q_arm_home)
    summary = {
        "ee_drift_max_m": float(drift.max()),
        "elbow_travel_m": float(elbow.max()),
        "duration_s": float(duration),
        "ee_orientation_drift_max_rad": float(ori.max()),
        "joint_travel_rad": np.ptp(np.vstack([setup.q_arm_home, Q]), axis=0).tolist(),
        "immobile_joints_at_start": [setup.arm.joint_names[i] for i in immobile_joints(N0)],
        "force_map_T_fm": direction.tolist(),
    }
    return {"summary": summary, "t": t, "q": Q, "drift": drift, "elbow": elbow}


# -- admittance (Fig. 8a) ---------------------------------------------------------------------
def run_admittance(cfg: AdmittanceBench, params: AdmittanceParams | None = None) -> dict:
    """A 1-D force profile on one axis; returns the summary and the series."""
    p = params or AdmittanceParams()
    adm = Admittance(p)
    duration = cfg.profile[-1][0]
    steps = round(duration / p.dt)
    if steps < 1:
        raise InvalidInput(f"the admittance profile lasts {duration} s, less than dt = {p.dt} s")
    t = np.arange(1, steps + 1) * p.dt
    ts = np.array([q[0] for q in cfg.profile])
    vs = np.array([q[1] for q in cfg.profile])
    F = np.interp(t, ts, vs)
    # a step (two points with the same t) switches at that instant
    v = np.empty(steps)
    x = np.empty(steps)
    w = np.zeros(6)
    for k in range(steps):
        w[cfg.axis] = F[k]
        adm.step(w)
        v[k] = adm._state[12 + cfg.axis]
        x[k] = adm._state[cfg.axis]
    below = np.abs(F) < p.coulomb
    first_above = int(np.argmax(~below)) if (~below).any() else steps
    last_above = steps - 1 - int(np.argmax(~below[::-1])) if (~below).any() else -1
    push = F[last_above] if last_above >= 0 else 0.0
    released = v[last_above + 1 :] if last_above >= 0 else v
    signs = released[np.abs(released) > 0]
    summary = {
        "max_speed_below_fc_m_s": float(np.abs(v[:first_above]).max()) if first_above else 0.0,
        "steady_state_speed_m_s": float(v[last_above]) if last_above >= 0 else 0.0,
        "expected_steady_state_speed_m_s": float(
            math.copysign(max(abs(push) - p.coulomb, 0.0), push) / p.damping
        ),
        "sign_changes_after_release": int(np.sum(signs[1:] * signs[:-1] < 0)),
        "stop_time_after_release_s": float(np.argmax(released == 0) * p.dt)
        if (released == 0).any()
        else None,
        "final_speed_m_s": float(v[-1]),
    }
    return {"summary": summary, "t": t, "force": F, "v": v, "x": x}


# -- rates ------------------------------------------------------------------------------------
RATE_REFERENCES: dict[str, tuple[str, float | None, float | None]] = {
    # key: (label, the paper's rate [Hz], this project's target [Hz])
    "iiwa_ik_hz": ("iiwa IK step (DLS + null space + limits)", 50e3, 100e3),
    "dual_step_ik_hz": ("dual-step IK step (both steps)", 1e3, 10e3),
    "admittance_step_hz": ("6-DOF admittance step", 20e3, 200e3),
    "fk_jacobian_floor_hz": ("pinocchio FK + Jacobian floor", None, None),
}
"""What each rate is compared with: the paper's C++ rates ("Compute IK of the KUKA robot
(> 50 kHz)", "the IK of the snake system and the virtual joints (> 1 kHz)", the admittance
discretised at 50 µs, i.e. 20 kHz) and the targets of the control issue."""


def measure_rates(setup: BenchSetup, cfg: BenchConfig, clock: Clock) -> dict:
    """Iterations per second, in-process, best of ``repeats`` runs of ``iterations`` calls."""
    n, reps = cfg.rates.iterations, cfg.rates.repeats

    def best(fn: Callable[[], object], iters: int) -> float:
        fn()
        t_best = math.inf
        for _ in range(reps):
            t0 = clock()
            for _ in range(iters):
                fn()
            t_best = min(t_best, clock() - t0)
        return iters / t_best

    q = setup.q_arm_home.copy()
    ik = ArmIK(setup.arm, "snake_base", dt=1e-3)
    T_target = ik.pose(q)
    T_target[:3, 3] += 1e-4
    dq0 = np.zeros(7)
    dq0[2] = 1e-4
    model, data, fid = ik.model, ik.data, ik.fid

    def floor() -> None:
        pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        _ = data.oMf[fid].homogeneous

    ds = _dual_step(setup, cfg.ik.dual_step, 1e-3, True)
    st = ds.initial_state(setup.q_arm_home, setup.q_snake_home)
    T_tip = setup.home_tip_pose()
    T_tip[:3, 3] += 1e-4 * setup.T_world_rcm[:3, 2]
    adm = Admittance()
    wrench = np.array([1.0, 0.5, 0.0, 0.1, 0.0, 0.05])
    return {
        "iiwa_ik_hz": best(lambda: ik.step(q, T_target, dq0), n),
        "dual_step_ik_hz": best(lambda: ds.step(st, T_tip), max(n // 10, 1)),
        "admittance_step_hz": best(lambda: adm.step(wrench), n),
        "fk_jacobian_floor_hz": best(floor, n),
    }


def warm_up(setup: BenchSetup, cfg: BenchConfig) -> None:
    """Compile (or load from numba's cache) every kernel the benchmarks use, untimed."""
    poses = line_trajectory(setup, cfg.ik.line, 2)
    for m in IK_METHODS:
        run_ik_case(setup, cfg.ik, "warm-up", poses, m)
    Admittance().step(np.zeros(6))
