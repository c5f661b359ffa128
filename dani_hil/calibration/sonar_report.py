"""Files of a sonar calibration: the per-cell CSV and a Fig. 5-style PNG (matplotlib, Agg,
imported only here). matplotlib is the ``plots`` extra (``pip install 'dani-hil[plots]'``):
about 100 MB for this one figure, so a plain install has no plot and says how to get one."""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path

from dani_hil.calibration.sonar_analysis import CellTable, SonarCalibration
from dani_hil.robot.tomlfile import atomic_write_text

PLOTS_HINT = "pip install 'dani-hil[plots]'"


def plotting_available() -> bool:
    """True when matplotlib can be imported (the ``plots`` extra is installed)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


CSV_HEADER = ("distance_m", "period_ms", "angle_deg", "n", "n_valid", "mean_m", "std_m")


def write_csv(path: str | os.PathLike[str], table: CellTable) -> None:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CSV_HEADER)
    for d, p, a, n, nv, mean, std in table.rows():
        writer.writerow([f"{d:g}", f"{p * 1000:g}", f"{a:g}", n, nv, f"{mean:.5f}", f"{std:.5f}"])
    atomic_write_text(path, buffer.getvalue())


def write_plot(
    path: str | os.PathLike[str], table: CellTable, calibration: SonarCalibration
) -> None:
    """Mean and standard deviation against servo angle, one line per distance, one column per
    sample period; the stable window shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    periods = table.periods_s
    fig, axes = plt.subplots(
        2, periods.size, figsize=(3.2 * periods.size + 1, 6), sharex=True, squeeze=False
    )
    lo, hi = calibration.stable_window_deg
    for j, period in enumerate(periods):
        top, bottom = axes[0, j], axes[1, j]
        for i, distance in enumerate(table.distances_m):
            top.plot(table.angles_deg, table.mean_m[i, j], marker=".", label=f"{distance:g} m")
            bottom.plot(table.angles_deg, table.std_m[i, j] * 1000, marker=".")
        for ax in (top, bottom):
            ax.axvspan(lo, hi, color="tab:green", alpha=0.1)
            ax.grid(True, alpha=0.3)
        top.set_title(f"{period * 1000:g} ms")
        bottom.set_xlabel("servo angle (deg)")
    axes[0, 0].set_ylabel("mean range (m)")
    axes[1, 0].set_ylabel("std (mm, log)")
    axes[0, 0].legend(fontsize="small")
    for ax in axes[1]:
        ax.set_yscale("log")  # a lost or multipath echo is 100x the range noise
    fig.suptitle(
        f"sonar vs flat wall: sigma_d(1 m) = {calibration.sigma_d_m * 1000:.1f} mm, "
        f"stable {lo:g}..{hi:g} deg"
    )
    fig.tight_layout()
    target = Path(path)
    tmp = target.with_name(f".{target.name}.tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    os.replace(tmp, target)
