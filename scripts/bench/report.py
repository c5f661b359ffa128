"""Benchmark results as tables (terminal and Markdown), the machine and commit they come from,
and the generated docs/benchmarks.md."""

from __future__ import annotations

import json
import os
import platform
import subprocess
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from . import ROOT


@dataclass(frozen=True)
class Table:
    title: str
    columns: list[str]
    rows: list[list[str]]


def cell(value: Any) -> str:
    """One figure as text: floats to 4 significant digits (thousands grouped), None as -."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:,.0f}" if abs(value) >= 10_000 else f"{value:.4g}"
    if isinstance(value, int):
        return f"{value:,}" if abs(value) >= 1000 else str(value)
    if isinstance(value, str):
        return value
    return json.dumps(value, separators=(", ", ": "))


def tables(result: Mapping[str, Any], title: str = "") -> list[Table]:
    """The figures of ``result`` as tables: its plain figures in one; groups of plain figures
    with mostly the same names (``{"res_0.1": {...}, "res_0.01": {...}}``) side by side, a
    column each; a group holding groups (per scene, per variant) as tables of its own. A
    table's title is its path in ``result``."""
    plain = [(k, v) for k, v in result.items() if not isinstance(v, Mapping)]
    groups = {k: v for k, v in result.items() if isinstance(v, Mapping) and v}
    flat = {k: v for k, v in groups.items() if not any(isinstance(x, Mapping) for x in v.values())}
    out = []
    if plain:
        out.append(Table(title, ["figure", "value"], [[k, cell(v)] for k, v in plain]))
    for cluster in _alike(flat):
        keys = list(dict.fromkeys(k for name in cluster for k in flat[name]))
        rows = [[k, *(cell(flat[n][k]) if k in flat[n] else "" for n in cluster)] for k in keys]
        if len(cluster) == 1:
            name = cluster[0]
            out.append(Table(_path(title, name), ["figure", "value"], rows))
        else:
            out.append(Table(title, ["figure", *cluster], rows))
    for name, group in groups.items():
        if name not in flat:
            out += tables(group, _path(title, name))
    return out


def _path(title: str, name: str) -> str:
    return f"{title} / {name}" if title else name


def _alike(groups: Mapping[str, Mapping[str, Any]]) -> list[list[str]]:
    """The groups' names in clusters whose figures mostly share names (half of the smaller)."""
    clusters: list[list[str]] = []
    for name, group in groups.items():
        for cluster in clusters:
            first = set(groups[cluster[0]])
            if 2 * len(first & set(group)) >= min(len(first), len(group)):
                cluster.append(name)
                break
        else:
            clusters.append([name])
    return clusters


def render_text(result: Mapping[str, Any]) -> str:
    """The tables as aligned text for a terminal."""
    blocks = []
    for table in tables(result):
        lines = [table.columns, *table.rows]
        widths = [max(len(line[i]) for line in lines) for i in range(len(table.columns))]
        text = ["  ".join(c.ljust(w) for c, w in zip(line, widths, strict=True)).rstrip()
                for line in lines]  # fmt: skip
        blocks.append("\n".join(([table.title] if table.title else []) + text))
    return "\n\n".join(blocks)


def render_markdown(result: Mapping[str, Any]) -> str:
    """The tables in Markdown, a sub-table's path as its bold caption."""
    blocks = []
    for table in tables(result):
        lines = [f"**{table.title}**", ""] if table.title else []
        lines.append("| " + " | ".join(table.columns) + " |")
        lines.append("|" + "---|" * len(table.columns))
        lines += ["| " + " | ".join(row) + " |" for row in table.rows]
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def commit() -> str:
    """The checked-out commit, marked when the work tree holds changes not in it."""

    def git(*args: str) -> str:
        done = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)
        return done.stdout.strip() if done.returncode == 0 else ""

    head = git("rev-parse", "--short=12", "HEAD") or "unknown"
    dirty = git("status", "--porcelain", "--untracked-files=no")
    return f"{head} (with uncommitted changes)" if dirty else head


def machine() -> dict[str, str]:
    """What the figures were measured on."""
    import numpy

    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as info:
            for line in info:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": model,
        "cores": str(os.cpu_count()),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "os": platform.platform(),
    }


@dataclass(frozen=True)
class Section:
    """One benchmark's run inside ``all``."""

    name: str
    summary: str
    command: str
    wall_s: float
    load_before: float
    result: Mapping[str, Any] | None
    error: str | None = None


def benchmarks_page(
    sections: Sequence[Section], command: str, date: str, commit_id: str, host: Mapping[str, str]
) -> str:
    """docs/benchmarks.md: every benchmark's figures, the commit, the machine and the date."""
    lines = [
        "# Benchmark figures",
        "",
        f"Generated by `{command}`: rerun it to refresh this page rather than editing it.",
        "With `--quick` each benchmark makes a shorter run (what it shortens: development.md),",
        "so its figures are less precise than a full run's.",
        "",
        f"- date: {date}",
        f"- commit: `{commit_id}`",
        f"- machine: {host['cpu']}, {host['cores']} cores; Python {host['python']}, "
        f"numpy {host['numpy']}; {host['os']}",
        "",
        "Each benchmark ran alone, one after the other, as its own process. Wall-clock figures",
        "follow the machine's load (the 1-minute load average before each run is given: a",
        "shared machine's neighbours take CPU time); CPU-time figures, counts and map scores",
        "move much less. What each benchmark measures and its options:",
        "[development.md](development.md#benchmarks); the inputs and the reference",
        "implementation's figures: `scripts/bench/data/README.md`.",
    ]
    for s in sections:
        lines += ["", f"## {s.name}: {s.summary}", ""]
        lines.append(f"`{s.command}`: {s.wall_s:.0f} s, load average {s.load_before:.1f}.")
        lines.append("")
        if s.result is None:
            lines.append(f"Failed: {s.error}")
        else:
            lines.append(render_markdown(s.result))
    return "\n".join(lines) + "\n"
