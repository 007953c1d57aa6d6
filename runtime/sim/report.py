"""``wmr sim``'s results: one Run per controller and scenario, as JSON and as a comparison table."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from wmr.control.metrics import RejectionMetrics, TrackingMetrics
from wmr.control.simulation import SimResult
from wmr.runtime.sim.scenario import Scenario

#: Table 3 of the paper (simulation): RMSE, max and min of e = sqrt(ex^2 + ey^2), metres.
PAPER_TABLE_3: dict[tuple[str, str], tuple[float, float, float]] = {
    ("paper-line", "asmc"): (0.1400, 0.4431, 0.0),
    ("paper-line", "eso-asmc"): (0.1267, 0.4197, 0.0),
    ("paper-circle", "asmc"): (0.2957, 1.0, 0.0),
    ("paper-circle", "eso-asmc"): (0.2819, 1.0, 0.0),
}


def json_safe(value: Any) -> Any:
    """NaN and infinities (a diverged run's metrics) as null: the output stays valid JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


@dataclass(frozen=True, slots=True)
class Run:
    """One controller on one scenario: the pure simulation, or the loop in simulated time."""

    scenario: Scenario
    controller: str
    metrics: TrackingMetrics
    steps: int
    dt_s: float
    wall_s: float
    invalid_steps: int = 0
    result: SimResult | None = None  # the pure simulation's signals (for plots)
    events: list[dict[str, object]] | None = None  # a scenario with events: their outcomes
    final_state: str | None = None  # a loop run: the supervisor's state at the end
    mode: str = "pure"  # "pure" or "loop"
    rejection: RejectionMetrics | None = None
    twin_wall_s: float = 0.0
    trace: dict[str, np.ndarray] | None = None  # a loop run: its truth trace (for plots; TRACE_COLUMNS)

    @property
    def diverged(self) -> bool:
        return self.rejection is not None and self.rejection.diverged

    def as_json(self) -> dict[str, Any]:
        limit = self.scenario.setup.torque_limit_nm
        out: dict[str, Any] = {
            "scenario": self.scenario.name,
            "controller": self.controller,
            "duration_s": self.scenario.setup.duration_s,
            "dt_s": self.dt_s,
            **self.metrics.as_dict(),
            "steps": self.steps,
            "invalid_steps": self.invalid_steps,
            "wall_s": round(self.wall_s, 4),
            "realtime_factor": round(self.scenario.setup.duration_s / self.wall_s, 1)
            if self.wall_s > 0
            else None,
        }
        if self.rejection is not None:
            out.update(self.rejection.as_dict())
        out["torque_limit_nm"] = limit if math.isfinite(limit) else None
        out["twin_wall_s"] = round(self.twin_wall_s, 4)
        out["mode"] = self.mode
        if self.mode == "loop":
            out["final_state"] = self.final_state
        if self.events is not None:
            out["events"] = self.events
        out = json_safe(out)
        return out


def _fmt(v: float | None, digits: int = 4) -> str:
    if v is None or not math.isfinite(v):
        return "-"
    text = f"{v:.{digits}f}"
    return f"{v:.4g}" if len(text) > 11 else text  # a diverged run's numbers stay short


def _settling(r: RejectionMetrics | None) -> str:
    if r is None or r.settling_time_s is None:
        return "-"
    return f"{r.settling_time_s:.2f}"


def _layout(headers: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(headers)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in rows]
    return "\n".join(lines)


def _effort(m: TrackingMetrics) -> list[str]:
    return [
        _fmt(m.final_error_m),
        _fmt(m.velocity_rmse, 3),
        _fmt(m.torque_rms_nm, 2),
        _fmt(m.torque_tv, 0),
        _fmt(m.energy_j, 0),
    ]


def paper_table(runs: list[Run]) -> str:
    """The paper study beside its Table 3 (the layout of Table 3, unchanged since the first release)."""
    headers = ["scenario", "controller", "RMSE", "paper", "max", "paper", "min", "paper"]
    headers += ["final m", "vel RMSE", "tau RMS", "tau TV/s", "energy J"]
    rows: list[list[str]] = []
    for r in runs:
        m = r.metrics
        pv = PAPER_TABLE_3.get((r.scenario.name, r.controller), (None, None, None))
        rows.append([
            r.scenario.name, r.controller, _fmt(m.rmse_m), _fmt(pv[0]), _fmt(m.max_error_m), _fmt(pv[1]),
            _fmt(m.min_error_m), _fmt(pv[2]), *_effort(m),
        ])  # fmt: skip
    return _layout(headers, rows)


def comparison_table(runs: list[Run], with_paper: bool = False) -> str:
    """Tracking, rejection (against the twin) and effort, one row per run."""
    if with_paper:
        return paper_table(runs)
    headers = ["scenario", "controller", "mode", "RMSE m", "max m", "final m", "dist RMS", "dist max"]
    headers += ["steady m"]
    headers += ["settle s", "diverged", "tau peak", "tau RMS", "tau TV/s", "energy J"]
    rows: list[list[str]] = []
    for r in runs:
        m, j = r.metrics, r.rejection
        rows.append(
            [
                r.scenario.name,
                r.controller,
                r.mode,
                _fmt(m.rmse_m),
                _fmt(m.max_error_m),
                _fmt(m.final_error_m),
                _fmt(j.disturbance_rms_m if j else None),
                _fmt(j.disturbance_max_m if j else None),
                _fmt(j.steady_state_error_m if j else None),
                _settling(j),
                ("YES" if j.diverged else "no") if j else "-",
                _fmt(j.torque_peak_nm if j else None, 1),
                _fmt(m.torque_rms_nm, 2),
                _fmt(m.torque_tv, 0),
                _fmt(m.energy_j, 0),
            ]
        )
    return _layout(headers, rows)


TABLE_LEGEND = """\
RMSE, max, final: tracking error (in the loop on the estimated pose, as on the robot); the rest on the true P:
dist RMS/max: |P - P_twin|, the twin being the same run without slip, load and plant mismatch;
steady: RMS error over the last 20 %; settle: from the end of the slip until within 0.02 m (- never or
undefined); diverged: docs/scenarios.md; tau peak: max |tau| applied (N m)"""
