"""The benchmark runner (``python -m scripts.bench``) as a real subprocess: its list, one
benchmark's figures as JSON, a benchmark parsing its own options, the generated page."""

from __future__ import annotations

import json
import platform
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCH = [sys.executable, "-m", "scripts.bench"]


def bench(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*BENCH, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout,
        stdin=subprocess.DEVNULL, check=False,
    )  # fmt: skip


def names(listing: str) -> list[str]:
    return [line.split()[0] for line in listing.splitlines() if line.startswith("  ")]


def test_the_list_names_a_module_for_every_benchmark() -> None:
    done = bench()
    assert done.returncode == 0, done.stderr
    listed = names(done.stdout)
    assert "pose_filter" in listed and "mission" in listed and len(listed) >= 10
    for name in listed:
        assert (ROOT / "scripts" / "bench" / f"{name}.py").is_file(), name
    assert not list((ROOT / "scripts").glob("bench_*.py"))  # one home for the benchmarks


def test_quick_json_run_prints_only_measured_figures_and_writes_them(tmp_path: Path) -> None:
    out = tmp_path / "pose.json"
    done = bench("pose_filter", "--quick", "--json", "--json-out", str(out), "--samples", "500")
    assert done.returncode == 0, done.stderr
    figures = json.loads(done.stdout)  # stdout holds the JSON alone; the table went to stderr
    assert figures["samples"] == 500  # an explicit option wins over --quick's default
    for key in ("ekf_step_us", "history_query_batch_us_per_time", "history_query_single_us"):
        assert isinstance(figures[key], float) and figures[key] > 0, key
    assert "ekf_step_us" in done.stderr
    assert json.loads(out.read_text()) == figures


def test_a_benchmark_with_its_own_parser_gets_its_options_and_gives_json() -> None:
    done = bench("mapping", "--json", "--repeats", "3")
    assert done.returncode == 0, done.stderr
    figures = json.loads(done.stdout)
    fine, coarse = figures["res_0.01"], figures["res_0.1"]
    assert coarse["repeats"] == 3 and coarse["readings"] == 181  # the sweep in scripts/bench/data
    assert coarse["ms_per_sweep"] > 0 and fine["cpu_ms_per_sweep"] > 0


def test_bad_input_is_one_line_and_exit_2(tmp_path: Path) -> None:
    done = bench("no_such_benchmark")
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1
    done = bench("tui", "--frames", "0")
    assert done.returncode == 2 and done.stderr.strip().splitlines() == [
        "bench tui: error: --frames must be at least 1"
    ]


def test_all_writes_a_page_with_the_figures_commit_and_machine(tmp_path: Path) -> None:
    listed = names(bench().stdout)
    page = tmp_path / "benchmarks.md"
    skip = [n for n in listed if n != "pose_filter"]
    done = bench("all", "--quick", "--write-docs", str(page), "--skip", *skip)
    assert done.returncode == 0, done.stderr
    text = page.read_text()
    commit = subprocess.run(
        ["git", "rev-parse", "--short=12", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    assert f"`{commit}" in text and f"Python {platform.python_version()}" in text
    assert "## pose_filter:" in text and "| ekf_step_us |" in text
    assert "## mission" not in text
