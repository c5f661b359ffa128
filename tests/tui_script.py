"""A fixed scripted feed for the TUI tests: real protocol messages and view types, no robot."""

from __future__ import annotations

import math

from dani_hil.protocol.messages import Log, Nack, Sonar, Status, StatusFlag
from dani_hil.tui.feed import FeedStep
from dani_hil.tui.model import LinkView, LinkViewState, LogLine, MapView, MissionView, PoseView
from dani_hil.tui.synthetic import room_probability_grid


def fixed_script() -> list[FeedStep]:
    """A mid-mission state: map, path, a sonar beam, armed and linked."""
    grid = MapView(room_probability_grid(60, 90, seed=3), 0.1, (0.0, 0.0), version=1)
    steps: list[FeedStep] = [
        FeedStep(0.0, LinkView(LinkViewState.CONNECTING, port="mock:paper-1?seed=1")),
        FeedStep(0.1, LogLine(0.1, "info", "opening mock:paper-1?seed=1")),
        FeedStep(0.2, grid),
    ]
    for k in range(40):  # a path curving across the room
        a = k / 39
        pose = PoseView(
            1.5 + 4.5 * a,
            2.5 + 0.8 * math.sin(3 * a),
            0.6 * math.cos(3 * a),
            0.01 + 0.02 * a,
            0.012 + 0.02 * a,
            math.radians(0.5 + 2 * a),
        )
        steps.append(FeedStep(0.3 + 0.01 * k, pose))
    steps += [
        FeedStep(
            0.8,
            Status(
                device_time_us=1_000_000,
                battery_mv=12_340,
                flags=int(StatusFlag.ARMED | StatusFlag.MOVING),
            ),
        ),
        FeedStep(
            0.81, Sonar(device_time_us=1_010_000, servo_angle_cdeg=3000, range_mm=1450, status=0)
        ),
        FeedStep(0.82, Log(severity=2, text=b"servo near limit")),
        FeedStep(0.83, Nack(ref_seq=7, ref_msg_id=4, error_code=5)),
        FeedStep(0.84, MissionView(mode="monitor", state="teleop", note="scripted feed")),
        FeedStep(
            0.85,
            LinkView(
                LinkViewState.CONNECTED,
                port="mock:paper-1?seed=1",
                frames_per_s=72.5,
                bad_frames={"crc": 2, "cobs": 1},
                lost_frames=3,
                rtt_s=0.00042,
                time_offset_s=-0.0123,
                last_heard_s=0.02,
            ),
        ),
    ]
    return steps


def disconnect_step(t_s: float) -> FeedStep:
    return FeedStep(
        t_s,
        LinkView(
            LinkViewState.DISCONNECTED,
            detail="reopening: retry 2 in 1.0 s",
            port="mock:paper-1?seed=1",
            last_heard_s=4.2,
        ),
    )
