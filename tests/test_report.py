"""report.html of a senseexpo-bench run: its content, and loading it in a real headless Chromium (offline, no server)."""

from __future__ import annotations

import os
import re
import shutil
from html.parser import HTMLParser
from pathlib import Path

import pytest

from senseexpo_gym.evaluation.cli import main as bench_main

#: CI sets this: the browser test must run there, never skip.
REQUIRE_BROWSER = os.environ.get("SENSEEXPO_REQUIRE_BROWSER") == "1"
POLICIES = ("nearest_frontier", "senseexpo_frontier")


class _Sources(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.sources: list[tuple[str, str]] = []

    def handle_starttag(self, tag, attrs):
        for name, value in attrs:
            if name in ("src", "href"):
                self.sources.append((tag, value))


@pytest.fixture(scope="module")
def bench_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("report-run") / "run"
    argv = ["--maps", "procedural:house:1", "--policies", *POLICIES, "--max-steps", "60", "--predictor", "smoothing",
            "--out", str(out), "--no-progress", "--replays", "1", "--replay-format", "gif", "mp4"]
    assert bench_main(argv) == 0
    return out


def test_report_holds_tables_replays_and_provenance_with_relative_links(bench_run):
    text = (bench_run / "report.html").read_text()
    for policy in POLICIES:
        assert re.search(rf"<td>{policy}</td><td class='num'>1</td>", text)  # a row in the time-to-coverage tables
    assert "observed coverage" in text and "map coverage" in text
    assert "--replays 1" in text and "wall time" in text and "CPU cores" in text
    parser = _Sources()
    parser.feed(text)
    kinds = sorted({(tag, Path(src).suffix) for tag, src in parser.sources})
    assert kinds == [("img", ".gif"), ("img", ".png"), ("source", ".mp4")]
    for _, src in parser.sources:  # everything lives in the run folder, linked relatively: the folder opens anywhere
        assert not src.startswith(("/", "http:", "https:", "file:")), src
        assert (bench_run / src).is_file(), src
    assert len([s for t, s in parser.sources if t == "source"]) == len(POLICIES)


def _chromium() -> str | None:
    return os.environ.get("CHROMIUM_PATH") or shutil.which("chromium") or shutil.which("chromium-browser")


def test_report_loads_in_headless_chromium_with_every_image_and_video(bench_run, tmp_path):
    executable = _chromium()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sync_playwright = None
    if executable is None or sync_playwright is None:
        message = "needs Debian's chromium (apt-get install chromium) and playwright (the test extra)"
        if REQUIRE_BROWSER:
            pytest.fail(message)
        pytest.skip(message)
    moved = tmp_path / "copied-elsewhere"  # the folder works wherever it is copied
    shutil.copytree(bench_run, moved)
    problems: list[str] = []
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=executable, args=["--no-sandbox"])
        try:
            page = browser.new_page()
            page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
            page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
            page.on("requestfailed", lambda r: problems.append(f"request failed: {r.url} {r.failure}"))
            page.goto((moved / "report.html").as_uri(), wait_until="load")
            images = page.eval_on_selector_all("img", "els => els.map(e => [e.getAttribute('src'), e.complete, e.naturalWidth])")
            page.wait_for_function("() => [...document.querySelectorAll('video')].every(v => v.readyState >= 2 || v.error)",
                                   timeout=30_000)
            videos = page.eval_on_selector_all("video", "els => els.map(e => [e.currentSrc, e.readyState, e.error && e.error.code, e.videoWidth])")
        finally:
            browser.close()
    assert len(images) == 1 + len(POLICIES)  # the curves and one GIF (the video's fallback) per replay
    assert all(complete and width > 0 for _, complete, width in images), images
    assert len(videos) == len(POLICIES)
    assert all(ready >= 2 and error is None and width > 0 for _, ready, error, width in videos), videos
    assert problems == []
