"""A plain reference implementation of the paper circle with ESO-ASMC, from docs/model.md alone.

Usage: ``python -m bench.naive_sim [--duration S]``: runs it, runs ``wmr.control.simulation.simulate`` on
the same closed loop, and prints both sets of Table 3 metrics and how far apart they are.

Plain floats, no numpy, nothing of the project: the model of docs/model.md written down once, the way
one would write it without a framework. RK4 plant with the paper's skid and slip (one 1 ms substep
per step, the torque held over it), the kinematic law (13) and its derivative on P, a two-state linear
ESO per channel (exact discretisation, w_o = 20 rad/s, fed the applied torque), ASMC (24)-(27) with
sign switching, mu_hat(0) = 1.5, eta = 0.5, mu_hat projected on [0, 5]. The robot starts at rest with
P at the origin, heading 0. Every step records (t, x_P, y_P, x_d, y_d, tau_r, tau_l); the metrics are
computed from the record at the end. It is the yardstick of bench/sim_speed.py ``--vs-naive``.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from math import cos, exp, sin, sqrt


def naive_circle(duration_s: float = 10.0, dt: float = 0.001) -> dict[str, float]:
    """The paper circle x_d = sin t, y_d = cos t with ESO-ASMC; Table 3's metrics of P's error."""
    m, inertia, i_w, r, b, d = 76.0, 4.8, 0.00072, 0.06, 0.20, 0.18  # Table 1
    m11 = m + 2.0 * i_w / (r * r)
    m22 = inertia + m * d * d + 2.0 * i_w * b * b / (r * r)
    k1, k2, k3 = 1.0, 1.5, 2.2  # kinematic gains
    lam, eta, mu_lo, mu_hi = 0.5, 0.5, 0.0, 5.0  # ASMC
    p = exp(-20.0 * dt)  # ESO, w_o = 20 rad/s
    l1, l2 = 1.0 - p * p, (1.0 - p) ** 2 / dt

    def slip(t: float) -> tuple[float, float, float, float, float, float]:
        e1 = exp(-t)
        e3 = e1 * e1 * e1
        return (
            0.5 * e1,
            0.5 * e3 + 0.1 * e1,
            0.5 * e3 - 0.1 * e1,
            -0.5 * e1,
            -1.5 * e3 - 0.1 * e1,
            -1.5 * e3 + 0.1 * e1,
        )

    def deriv(s: list[float], sl: tuple[float, ...], tr: float, tl: float) -> list[float]:
        phi, v, w = s[2], s[5], s[6]
        u, thr, thl, du, dthr, dthl = sl
        dv, dw = r * (thr + thl) / 2.0, r * (thr - thl) / (2.0 * b)
        ddv, ddw = r * (dthr + dthl) / 2.0, r * (dthr - dthl) / (2.0 * b)
        vb, wb = v - dv, w - dw  # the body's forward velocity of P and its true yaw rate
        lat = d * wb + u  # lateral velocity of the centroid C
        v_dot = ddv + ((tr + tl) / r + m * d * wb * wb - i_w / r * (dthr + dthl) + m * wb * u) / m11
        w_dot = ddw + (b * (tr - tl) / r - m * d * wb * vb - m * d * du - i_w * b / r * (dthr - dthl)) / m22
        c, sn = cos(phi), sin(phi)
        return [vb * c - lat * sn, vb * sn + lat * c, wb, (v + b * w) / r, (v - b * w) / r, v_dot, w_dot]

    s = [d, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # x_C, y_C, phi, psi_r, psi_l, v, w: P at the origin
    z1v, z2v, z1w, z2w = 0.0, 0.0, 0.0, 0.0  # ESO states
    int_v = int_w = 0.0
    mu_v = mu_w = 1.5
    f_v = f_w = tr = tl = 0.0
    rec: list[tuple[float, ...]] = []
    n = round(duration_s / dt)
    for k in range(n + 1):
        t = k * dt
        x, y, phi, _, _, v, w = s
        xp, yp = x - d * cos(phi), y - d * sin(phi)
        if k > 0:  # the ESO: predict with the applied torque of the last step, correct with zeta
            pv = z1v + dt * (f_v + (tr + tl) / (r * m11) + z2v)
            pw = z1w + dt * (f_w + b * (tr - tl) / (r * m22) + z2w)
            z1v, z2v = pv + l1 * (v - pv), z2v + l2 * (v - pv)
            z1w, z2w = pw + l1 * (w - pw), z2w + l2 * (w - pw)
        else:
            z1v, z1w = v, w
        xd, yd, phid, vd, wd = sin(t), cos(t), -t, 1.0, -1.0  # Table 2 circle
        # kinematic law (13) and its derivative (the reference speeds are constant)
        ex, ey = xd - xp, yd - yp
        xe, ye = cos(phi) * ex + sin(phi) * ey, cos(phi) * ey - sin(phi) * ex
        pe = (phid - phi + math.pi) % (2.0 * math.pi) - math.pi
        v_c = vd * cos(pe) + k1 * xe
        w_c = wd + vd * (k2 * ye + k3 * sin(pe))
        xe_dot, ye_dot, pe_dot = vd * cos(pe) - v + ye * w, vd * sin(pe) - xe * w, wd - w
        v_c_dot = -vd * sin(pe) * pe_dot + k1 * xe_dot
        w_c_dot = vd * (k2 * ye_dot + k3 * cos(pe) * pe_dot)
        # ASMC (24)-(27), sign switching, minus the ESO's disturbance estimate
        e_v, e_w = v_c - v, w_c - w
        int_v += e_v * dt
        int_w += e_w * dt
        s_v, s_w = e_v + lam * int_v, e_w + lam * int_w
        mu_v = min(mu_hi, max(mu_lo, mu_v + eta * abs(s_v) * dt))
        mu_w = min(mu_hi, max(mu_lo, mu_w + eta * abs(s_w) * dt))
        f_v, f_w = m * d * w * w / m11, -m * d * v * w / m22
        a_v = v_c_dot - f_v + lam * e_v + mu_v * math.copysign(s_v != 0.0, s_v) - z2v
        a_w = w_c_dot - f_w + lam * e_w + mu_w * math.copysign(s_w != 0.0, s_w) - z2w
        tr = r / 2.0 * (m11 * a_v + m22 * a_w / b)
        tl = r / 2.0 * (m11 * a_v - m22 * a_w / b)
        rec.append((t, xp, yp, xd, yd, tr, tl))
        if k < n:  # RK4, the torque held over the step
            s1, sm, s2 = slip(t), slip(t + dt / 2.0), slip(t + dt)
            a1 = deriv(s, s1, tr, tl)
            a2 = deriv([q + dt / 2.0 * a for q, a in zip(s, a1, strict=True)], sm, tr, tl)
            a3 = deriv([q + dt / 2.0 * a for q, a in zip(s, a2, strict=True)], sm, tr, tl)
            a4 = deriv([q + dt * a for q, a in zip(s, a3, strict=True)], s2, tr, tl)
            s = [
                q + dt / 6.0 * (a + 2.0 * (bb + c) + e)
                for q, a, bb, c, e in zip(s, a1, a2, a3, a4, strict=True)
            ]
    err = [sqrt((xd - xp) ** 2 + (yd - yp) ** 2) for _, xp, yp, xd, yd, _, _ in rec]
    return {
        "rmse_m": sqrt(sum(e * e for e in err) / len(err)),
        "max_error_m": max(err),
        "min_error_m": min(err),
        "final_error_m": err[-1],
        "torque_rms_nm": sqrt(sum(0.5 * (q[5] ** 2 + q[6] ** 2) for q in rec) / len(rec)),
    }


def project_circle(duration_s: float = 10.0, dt: float = 0.001) -> dict[str, float]:
    """The same closed loop through the project: simulate() of the paper circle with eso-asmc."""
    from wmr.control.asmc import AsmcController
    from wmr.control.eso import LinearEso
    from wmr.control.simulation import SimSetup, simulate
    from wmr.control.slip import PaperSlip
    from wmr.control.trajectories import PAPER_CIRCLE

    ctl = AsmcController(observers=(LinearEso(20.0), LinearEso(20.0)))
    res = simulate(SimSetup(PAPER_CIRCLE, PaperSlip(), duration_s=duration_s, dt_s=dt), ctl)
    assert res.metrics is not None
    return {key: float(getattr(res.metrics, key)) for key in naive_circle(0.01, dt)}


def agreement(duration_s: float = 10.0) -> tuple[dict[str, float], dict[str, float], float]:
    """(naive metrics, project metrics, the largest absolute difference between them)."""
    a, b = naive_circle(duration_s), project_circle(duration_s)
    return a, b, max(abs(a[key] - b[key]) for key in a)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.naive_sim", description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds (default 10)")
    args = ap.parse_args(argv)
    a, b, worst = agreement(args.duration)
    print(f"{'metric':<14} {'naive':>12} {'simulate()':>12} {'|diff|':>9}")
    for key in a:
        print(f"{key:<14} {a[key]:12.6f} {b[key]:12.6f} {abs(a[key] - b[key]):9.1e}")
    ok = worst < 1e-4
    print(f"{'AGREE' if ok else 'DISAGREE'}: largest difference {worst:.1e} (tolerance 1e-4)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
