"""The tick record: what the loop hands over at the telemetry rate, in a fixed layout, and the payloads
built from it off the loop (the state and odometry samples of runtime/telemetry/schema.py).

A record is a list of ``SIZE`` fields at fixed indices (``FIELDS`` names them). ``fill`` writes a
tick's values into one, in place: each field is a number or a reference to a value the tick already
holds and never changes (the safety state's name, the reasons tuple, the range sensors' tuple, the
path id, the estimator's covariance tuples, the loop's p99 figures), so filling a preallocated record
builds nothing beyond what the tick's own accessors return. ``samples`` turns one into the state and
odometry samples that ``state_sample`` and ``odom_sample`` give for the same values: the same JSON,
field for field (tests/runtime/telemetry/test_telemetry_sender.py).

Two consumers: the telemetry sender (runtime/telemetry/sender.py: a ring of preallocated records,
encoded and put by its own thread) and the Foxglove channels of ``wmr run --record``
(runtime/record/foxglove_channels.py: a copy of the tick's record queued to the recording's writer).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from wmr.runtime.telemetry.scene import proximity_block
from wmr.runtime.telemetry.schema import odom_sample, state_sample, wrap_pi

if TYPE_CHECKING:
    from wmr.control.controller import ControllerStatus
    from wmr.control.estimator import PoseEstimator
    from wmr.control.types import Reference
    from wmr.runtime.loop.paths import PathProgress
    from wmr.runtime.safety import SafetyInputs, SafetyOutput

FIELDS = (
    "tick", "t_s", "mono_ns", "unix_s", "x", "y", "yaw",
    "x_d", "y_d", "phi_d", "v_d", "w_d", "x_e", "y_e", "phi_e",
    "v", "w", "v_c", "w_c", "tau_cmd_r", "tau_cmd_l", "tau_r", "tau_l",
    "d_v", "d_w", "mu_v", "mu_w", "safety", "reasons",
    "wake_p99_us", "compute_p99_us", "overruns", "missed_ticks",
    "path_id", "path_done_m", "path_left_m", "path_time_to_go_s", "path_started",
    "proximity", "ranges", "clearance_m", "obstacle", "obstacle_m", "touch",
    "pose_cov", "cov_diag",
)  # fmt: skip
SIZE = len(FIELDS)
(
    TICK, T_S, MONO_NS, UNIX_S, X, Y, YAW,
    X_D, Y_D, PHI_D, V_D, W_D, X_E, Y_E, PHI_E,
    V, W, V_C, W_C, CMD_R, CMD_L, TAU_R, TAU_L,
    D_V, D_W, MU_V, MU_W, SAFETY, REASONS,
    WAKE_P99, COMPUTE_P99, OVERRUNS, MISSED,
    PATH_ID, PATH_DONE, PATH_LEFT, PATH_TTG, PATH_STARTED,
    PROXIMITY, RANGES, CLEARANCE, OBSTACLE, OBSTACLE_M, TOUCH,
    POSE_COV, COV_DIAG,
) = range(SIZE)  # fmt: skip


def new_record() -> list[Any]:
    return [None] * SIZE


def fill(
    rec: list[Any],
    tick: int,
    now_s: float,
    mono_ns: int,
    unix_s: float,
    pose: tuple[float, float, float],
    ref: Reference,
    status: ControllerStatus,
    v: float,
    w: float,
    cmd_r: float,
    cmd_l: float,
    tau_r: float,
    tau_l: float,
    out: SafetyOutput,
    wake_p99_us: float,
    compute_p99_us: float,
    overruns: int,
    missed_ticks: int,
    progress: PathProgress | None,
    path_tau_s: float,
    prox: tuple[bool, bool, bool] | None,
    inp: SafetyInputs | None,
    est: PoseEstimator | None,
) -> None:
    """One tick's values into ``rec`` (``SIZE`` fields), in place.

    ``prox``: (the robot has proximity sensors, an obstacle detector, a touch sensor), None for none;
    their readings are the safety inputs' (``inp``). ``est``: the estimator whose covariances odometry
    carries (None: no odometry). A path's progress is read here, in the loop's thread (the planned
    path keeps a search cursor)."""
    rec[TICK] = tick
    rec[T_S] = now_s
    rec[MONO_NS] = mono_ns
    rec[UNIX_S] = unix_s
    rec[X], rec[Y], rec[YAW] = pose
    rec[X_D] = ref.x_m
    rec[Y_D] = ref.y_m
    rec[PHI_D] = ref.phi_rad
    rec[V_D] = ref.v_mps
    rec[W_D] = ref.w_radps
    rec[X_E] = status.x_e
    rec[Y_E] = status.y_e
    rec[PHI_E] = status.phi_e
    rec[V] = v
    rec[W] = w
    rec[V_C] = status.v_c
    rec[W_C] = status.w_c
    rec[CMD_R] = cmd_r
    rec[CMD_L] = cmd_l
    rec[TAU_R] = tau_r
    rec[TAU_L] = tau_l
    rec[D_V] = status.d_hat_v
    rec[D_W] = status.d_hat_w
    rec[MU_V] = status.mu_hat_v
    rec[MU_W] = status.mu_hat_w
    rec[SAFETY] = out.state.value
    rec[REASONS] = out.reasons
    rec[WAKE_P99] = wake_p99_us
    rec[COMPUTE_P99] = compute_p99_us
    rec[OVERRUNS] = overruns
    rec[MISSED] = missed_ticks
    plan = progress.plan if progress is not None else None
    if plan is None:
        rec[PATH_ID] = None
    else:  # PathProgress.state's values, without its dict
        t = max(0.0, path_tau_s - plan.t_splice_s)
        p = plan.path
        rec[PATH_ID] = plan.path_id
        rec[PATH_DONE] = p.arc_length_at(t)
        rec[PATH_LEFT] = p.remaining_m(t)
        rec[PATH_TTG] = p.time_to_go_s(t)
        rec[PATH_STARTED] = path_tau_s >= plan.t_splice_s
    if prox is None or inp is None:
        rec[PROXIMITY] = False
    else:
        rec[PROXIMITY] = True
        rec[RANGES] = inp.ranges
        rec[CLEARANCE] = out.clearance_m
        rec[OBSTACLE] = inp.obstacle_detected if prox[1] else None
        rec[OBSTACLE_M] = inp.obstacle_distance_m
        rec[TOUCH] = inp.touch_pressed if prox[2] else None
    if est is None:
        rec[POSE_COV] = None
    else:
        rec[POSE_COV] = est.pose_covariance()
        rec[COV_DIAG] = est.covariance_diag()


def state_of(robot: str, rec: list[Any] | tuple[Any, ...]) -> dict[str, Any]:
    """The state sample (wmr.telemetry.state/1) of a record."""
    path = None
    if rec[PATH_ID] is not None:
        path = {
            "path_id": rec[PATH_ID],
            "done_m": rec[PATH_DONE],
            "left_m": rec[PATH_LEFT],
            "time_to_go_s": rec[PATH_TTG],
            "started": rec[PATH_STARTED],
        }
    prox = None
    if rec[PROXIMITY]:
        prox = proximity_block(rec[RANGES], rec[CLEARANCE], rec[OBSTACLE], rec[OBSTACLE_M], rec[TOUCH])
    return state_sample(
        robot=robot,
        t_s=rec[T_S],
        tick=rec[TICK],
        x=rec[X],
        y=rec[Y],
        yaw=wrap_pi(rec[YAW]),  # every published angle in (-pi, pi]: the reference's heading too
        x_d=rec[X_D],
        y_d=rec[Y_D],
        phi_d=wrap_pi(rec[PHI_D]),
        v_d=rec[V_D],
        w_d=rec[W_D],
        x_e=rec[X_E],
        y_e=rec[Y_E],
        phi_e=rec[PHI_E],
        v=rec[V],
        w=rec[W],
        v_c=rec[V_C],
        w_c=rec[W_C],
        tau_cmd_r=rec[CMD_R],
        tau_cmd_l=rec[CMD_L],
        tau_r=rec[TAU_R],
        tau_l=rec[TAU_L],
        d_v=rec[D_V],
        d_w=rec[D_W],
        mu_v=rec[MU_V],
        mu_w=rec[MU_W],
        safety=rec[SAFETY],
        reasons=rec[REASONS],
        wake_p99_us=rec[WAKE_P99],
        compute_p99_us=rec[COMPUTE_P99],
        overruns=rec[OVERRUNS],
        missed_ticks=rec[MISSED],
        mono_ns=rec[MONO_NS],
        path=path,
        proximity=prox,
    )


def odom_of(robot: str, rec: list[Any] | tuple[Any, ...]) -> dict[str, Any] | None:
    """The odometry sample (wmr.telemetry.odom/1) of a record; None when it has no estimator's."""
    cov = rec[POSE_COV]
    if cov is None:
        return None
    xx, xy, xa, yy, ya, aa = cov
    _, _, _, gyro_var, slip_var, skid_var = rec[COV_DIAG]
    return odom_sample(
        robot=robot,
        t_s=rec[T_S],
        mono_ns=rec[MONO_NS],
        unix_s=rec[UNIX_S],
        x=rec[X],
        y=rec[Y],
        yaw=wrap_pi(rec[YAW]),
        v=rec[V],
        w=rec[W],
        pose_cov=((xx, xy, xa), (xy, yy, ya), (xa, ya, aa)),
        twist_var=(slip_var, skid_var, gyro_var),  # what the encoders' v and the gyro's w lack
    )


def samples(robot: str, rec: list[Any] | tuple[Any, ...]) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """The state and odometry samples of one record."""
    return state_of(robot, rec), odom_of(robot, rec)
