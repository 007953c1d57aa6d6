"""The Foxglove layout shipped as docs/foxglove-layout.json, built with the SDK's layout types
(``foxglove.layouts``, so Foxglove reads it as its own).

``python -m wmr.runtime.foxglove.layout [ROBOT] > docs/foxglove-layout.json`` (ROBOT: ``sim`` by default;
a test keeps the docs copy equal to ``layout("sim")``). Left: a 3D panel in the ``map`` frame following
``base_link`` with the robot's tf, estimated pose and its covariance, reference, path ahead, trail and
scene; right: plots of the tracking error, the torques, the ESO's disturbance estimates and adaptive
gains, the loop's timing, an indicator of the safety state, its transitions, and the robot's log.
"""

from __future__ import annotations

import sys

import foxglove.layouts as fl

#: Indicator colours of the safety levels (runtime/foxglove/scalars.py SAFETY_LEVELS).
_LEVELS = (
    ("0", "#2fbf4f", "RUN"),
    ("1", "#f2c811", "SLOW"),
    ("2", "#ff8000", "STOP"),
    ("3", "#e31a1c", "ESTOP"),
)


def _plot(title: str, robot: str, fields: list[tuple[str, str]], y_label: str) -> fl.PlotPanel:
    return fl.PlotPanel(
        title=title,
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value=f"/{robot}/scalars.{path}", label=label, timestamp_method="receiveTime")
                for path, label in fields
            ],
            show_legend=True,
            legend_display="top",
            y_axis_label=y_label,
        ),
    )


def _three_d(robot: str) -> fl.ThreeDeePanel:
    topics: dict[str, fl.BaseRendererTopicSettings] = {
        f"/{robot}/pose": fl.BaseRendererPoseTopicSettings(visible=True, type="arrow", color="#1f77b4"),
        f"/{robot}/estimate": fl.BaseRendererPoseTopicSettings(
            visible=True, type="arrow", color="#1f77b4", show_covariance=True, covariance_color="#1f77b466"
        ),
        f"/{robot}/reference": fl.BaseRendererPoseTopicSettings(visible=True, type="arrow", color="#d62728"),
        f"/{robot}/path": fl.BaseRendererPosesTopicSettings(visible=True, type="line", line_width=0.03),
        f"/{robot}/trail": fl.BaseRendererPosesTopicSettings(visible=True, type="line", line_width=0.02),
        f"/{robot}/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
    }
    return fl.ThreeDeePanel(
        title=f"{robot} in map",
        config=fl.ThreeDeeConfig(follow_tf="map", fixed_frame="map", topics=topics),
    )


def layout(robot: str = "sim") -> fl.Layout:
    plots = [
        _plot(
            "tracking error",
            robot,
            [("error.position_m", "|P_d - P|"), ("error.x_e_m", "x_e"), ("error.y_e_m", "y_e")],
            "m",
        ),
        _plot(
            "wheel torques",
            robot,
            [
                ("torque.applied_r_nm", "right applied"),
                ("torque.applied_l_nm", "left applied"),
                ("torque.cmd_r_nm", "right commanded"),
                ("torque.cmd_l_nm", "left commanded"),
            ],
            "N m",
        ),
        _plot(
            "ESO disturbance estimates, adaptive gains",
            robot,
            [("eso.d_v", "d_v"), ("eso.d_w", "d_w"), ("gains.mu_v", "mu_v"), ("gains.mu_w", "mu_w")],
            "",
        ),
        _plot(
            "loop timing",
            robot,
            [("loop.wake_p99_us", "wake p99"), ("loop.compute_p99_us", "compute p99")],
            "us",
        ),
    ]
    safety = fl.SplitContainer(
        direction="row",
        items=[
            fl.SplitItem(
                proportion=1,
                content=fl.IndicatorPanel(
                    title="safety",
                    config=fl.IndicatorConfig(
                        path=f"/{robot}/scalars.safety.level",
                        style="background",
                        rules=[
                            fl.IndicatorRule(operator="=", raw_value=v, color=c, label=n)
                            for v, c, n in _LEVELS
                        ],
                        fallback_color="#8b008b",
                        fallback_label="FAULT",
                    ),
                ),
            ),
            fl.SplitItem(
                proportion=2,
                content=fl.StateTransitionsPanel(
                    title="safety state",
                    config=fl.StateTransitionsConfig(
                        paths=[
                            fl.StateTransitionsSeries(
                                value=f"/{robot}/scalars.safety.state",
                                label="state",
                                timestamp_method="receiveTime",
                            )
                        ]
                    ),
                ),
            ),
        ],
    )
    right = fl.SplitContainer(
        direction="column",
        items=[
            *(fl.SplitItem(proportion=1, content=p) for p in plots),
            fl.SplitItem(proportion=0.6, content=safety),
            fl.SplitItem(
                proportion=0.8,
                content=fl.LogPanel(title="log", config=fl.LogConfig(topic_to_render=f"/{robot}/log")),
            ),
        ],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(proportion=3, content=_three_d(robot)),
                fl.SplitItem(proportion=2, content=right),
            ],
        )
    )


def layout_json(robot: str = "sim") -> str:
    import json

    return json.dumps(json.loads(layout(robot).to_json()), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    sys.stdout.write(layout_json(args[0] if args else "sim"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
