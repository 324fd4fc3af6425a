"""``report.html``: one page per ``senseexpo-bench`` run, to look at rather than read.

The page sits in the run's output folder beside what it shows and links everything by relative
path, so the folder opens offline, with no server, wherever it is copied: the time-to-coverage
tables of both coverage measures (mean T and the paired ratio to the reference), the episode
terminations, the coverage curves (``curves_<dataset>.png``), the replays (``replays/``: a video
element playing the MP4, with the GIF inside it as the fallback, or the GIF alone) and the run's
provenance (command, commit and code identity, machine, wall time). No script, no external file:
a browser shows it as it is (``tests/test_report.py`` loads it in headless Chromium).
"""

from __future__ import annotations

import datetime as _dt
import html
import math
import os
import platform
import sys
from pathlib import Path
from typing import Any, Mapping, Sequence

from senseexpo_gym.atomic import atomic_write_bytes
from senseexpo_gym.evaluation.fingerprint import describe_code, git_commit
from senseexpo_gym.evaluation.results import COVERAGE_MEASURES, COVERAGE_THRESHOLDS, TERMINATIONS, EvaluationResult

REPORT_NAME = "report.html"

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
h1 { font-size: 1.5em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ddd; } h3 { font-size: 1.05em; }
table { border-collapse: collapse; margin: 0.6em 0 1.2em; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 3px 8px; text-align: left; } td.num { text-align: right; }
th { background: #f3f3f3; } .note { color: #555; font-size: 0.9em; }
.replays { display: flex; flex-wrap: wrap; gap: 16px; } figure { margin: 0; } figcaption { font-size: 0.85em; color: #444; }
video, img.replay { max-width: 560px; border: 1px solid #ccc; } img.curves { max-width: 100%; }
"""


def machine_description() -> str:
    """This machine in one line: OS, CPU, cores, Python (and torch when imported)."""
    torch = sys.modules.get("torch")
    parts = [platform.platform(), platform.machine(), f"{os.cpu_count()} CPU cores", f"Python {platform.python_version()}"]
    if torch is not None:
        parts.append(f"torch {torch.__version__}")
    return ", ".join(parts)


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return "n/a" if math.isnan(value) else f"{value:.3f}"
    return html.escape(str(value))


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td class='num'>{_cell(v)}</td>" if isinstance(v, (int, float)) else f"<td>{_cell(v)}</td>"
                                   for v in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def coverage_tables(result: EvaluationResult, reference: str | None) -> str:
    """Per dataset and coverage measure: policies x thresholds, each cell mean T and the mean paired ratio."""
    rows = result.ratio_table(reference)
    if not rows:
        return "<p>No episode finished.</p>"
    out = []
    for dataset in result.datasets():
        for measure in COVERAGE_MEASURES:
            chosen = [r for r in rows if r["dataset"] == dataset and r["measure"] == measure]
            if not chosen:
                continue
            ref = chosen[0]["reference"]
            policies = list(dict.fromkeys(r["policy"] for r in chosen))
            by = {(r["policy"], r["coverage"]): r for r in chosen}
            body = []
            for policy in policies:
                cells = []
                for t in COVERAGE_THRESHOLDS:
                    r = by.get((policy, t))
                    if r is None or r["reached"] == 0:
                        cells.append("never")
                        continue
                    ratio = r["mean_paired_ratio"]
                    cells.append(f"{r['mean_T']:.0f} ({'n/a' if math.isnan(ratio) else f'{ratio:.3f}'})")
                body.append([policy, by[(policy, COVERAGE_THRESHOLDS[0])]["episodes"], *cells])
            out.append(f"<h3>{html.escape(dataset)}: {html.escape(measure.replace('_', ' '))}</h3>")
            out.append(_table(["policy", "episodes", *(f"T{round(100 * t)}" for t in COVERAGE_THRESHOLDS)], body))
            out.append(f"<p class='note'>Mean T (steps) over the episodes that reached the level, and in brackets the mean "
                       f"over paired episodes of T / T({html.escape(ref)}).</p>")
    return "\n".join(out)


def termination_table(result: EvaluationResult) -> str:
    rows = result.termination_table()
    if not rows:
        return "<p>No episode.</p>"
    present = [t for t in TERMINATIONS if any(r.get(t) for r in rows)]
    return _table(["dataset", "policy", *present], [[r["dataset"], r["policy"], *(r.get(t, 0) for t in present)] for r in rows])


def _relative(path: Path, root: Path) -> str:
    return Path(os.path.relpath(Path(path).resolve(), root.resolve())).as_posix()


def replay_section(replays: Mapping[str, Sequence[Path]], root: Path) -> str:
    """A figure per replayed episode: the MP4 in a video element with the GIF as its fallback, or the GIF alone."""
    if not replays:
        return "<p>No replays in this run (<code>senseexpo-bench --replays N</code> renders N per policy).</p>"
    figures = []
    for episode_id, paths in replays.items():
        by_suffix = {Path(p).suffix: _relative(Path(p), root) for p in paths}
        gif, mp4 = by_suffix.get(".gif"), by_suffix.get(".mp4")
        alt = html.escape(episode_id)
        fallback = f"<img class='replay' src='{html.escape(gif)}' alt='{alt}'>" if gif else ""
        if mp4:
            media = (f"<video controls muted loop preload='auto' playsinline><source src='{html.escape(mp4)}' type='video/mp4'>"
                     f"{fallback}</video>")
        else:
            media = fallback
        figures.append(f"<figure>{media}<figcaption>{alt}</figcaption></figure>")
    return "<div class='replays'>" + "\n".join(figures) + "</div>"


def write_report(out_dir: str | os.PathLike, result: EvaluationResult, reference: str | None = None,
                 figures: Sequence[Path] = (), replays: Mapping[str, Sequence[Path]] | None = None,
                 command: str | None = None, wall_s: float | None = None) -> Path:
    """Write ``<out_dir>/report.html`` (atomically) for ``result``; returns its path."""
    root = Path(out_dir)
    commit = git_commit()
    provenance = [
        ["command", command or "(not given)"],
        ["commit", commit or "(not a git checkout)"],
        ["code", describe_code()],
        ["machine", machine_description()],
        ["wall time", "n/a" if wall_s is None else f"{wall_s:.1f} s"],
        ["written", _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")],
        ["episodes", f"{len(result.episodes)} ({sum(e.termination == 'error' for e in result.episodes)} failed)"],
    ]
    curves = "\n".join(f"<img class='curves' src='{html.escape(_relative(Path(f), root))}' alt='{html.escape(Path(f).stem)}'>"
                       for f in figures) or "<p>No figure.</p>"
    page = f"""<!DOCTYPE html>
<html lang="en">
<head><meta charset="utf-8"><title>senseexpo-bench report</title><style>{_STYLE}</style></head>
<body>
<h1>senseexpo-bench report</h1>
<h2>Time to coverage</h2>
{coverage_tables(result, reference)}
<h2>Terminations</h2>
{termination_table(result)}
<h2>Coverage curves</h2>
{curves}
<h2>Replays</h2>
{replay_section(replays or {}, root)}
<h2>Provenance</h2>
{_table(["", "this run"], provenance)}
</body>
</html>
"""
    return atomic_write_bytes(root / REPORT_NAME, page.encode("utf-8"))


__all__ = ["REPORT_NAME", "machine_description", "coverage_tables", "termination_table", "replay_section", "write_report"]
