"""Reading a run's files back: the pose error against the mock's truth in trajectory.csv
(what ``python -m scripts.bench mission`` prints per scene)."""

from __future__ import annotations

from pathlib import Path

from dani_hil.mission.report import pose_error


def test_the_pose_error_is_read_from_the_trajectory(tmp_path: Path) -> None:
    (tmp_path / "trajectory.csv").write_text(
        "t_s,x_m,y_m,yaw_rad,true_x_m,true_y_m,true_yaw_rad\n"
        "0.0000,1.00000,2.00000,0.00000,1.00000,2.00000,0.00000\n"
        "1.0000,1.30000,2.00000,0.10000,1.00000,2.40000,0.00000\n"
        "2.0000,2.00000,2.00000,3.14000,2.00000,2.10000,-3.14000\n"
        "3.0000,2.00000,2.00000,3.14000,,,\n"  # past the last TRUTH_POSE: no true pose
    )
    figures = pose_error(tmp_path / "trajectory.csv")
    assert figures["pose_error_max_m"] == 0.5  # the 0.3, 0.4 m row
    assert figures["pose_error_end_m"] == 0.1  # the last row with a true pose
    assert abs(figures["yaw_error_end_deg"] + 0.18) < 0.01  # across +-pi, the short way
    assert set(pose_error(tmp_path / "none.csv").values()) == {None}
