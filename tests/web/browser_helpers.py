"""Shared pieces of the console's browser tests: launching chromium, layout checks."""

from __future__ import annotations

import tempfile
from pathlib import Path

from playwright.sync_api import expect

__all__ = ["ARGS", "CHROMIUM", "SHOTS", "VIEWPORTS", "check_widths", "launch", "stop_reachable"]

CHROMIUM = "/usr/bin/chromium"
SHOTS = Path(__file__).resolve().parents[2] / "artifacts" / "screenshots"
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


#: The widths the console must work at: a laptop and a tablet (portrait).
VIEWPORTS = ((1366, 800), (768, 1024))


def check_widths(page, name: str, *, stop: bool, shot: bool = True, full_page: bool = True) -> None:
    """At each width: no sideways scrolling, STOP reachable (or absent), a screenshot."""
    for width, height in VIEWPORTS:
        page.set_viewport_size({"width": width, "height": height})
        page.wait_for_timeout(50)  # let ResizeObserver redraw the canvases
        no_horizontal_scroll(page)
        if stop:
            stop_reachable(page)
        else:
            expect(page.locator("#estop")).to_be_hidden()
        if shot:
            page.screenshot(path=str(SHOTS / f"{name}_{width}.png"), full_page=full_page)
    page.set_viewport_size({"width": VIEWPORTS[0][0], "height": VIEWPORTS[0][1]})


def no_horizontal_scroll(page) -> None:
    over = page.evaluate("document.documentElement.scrollWidth - window.innerWidth")
    assert over <= 1, f"page is {over} px wider than the window"


def stop_reachable(page) -> None:
    stop = page.locator("#estop")
    expect(stop).to_be_visible()
    box = stop.bounding_box()
    vw = page.viewport_size
    assert box is not None and box["width"] >= 80 and box["height"] >= 80
    assert box["x"] >= 0 and box["y"] >= 0
    assert box["x"] + box["width"] <= vw["width"] and box["y"] + box["height"] <= vw["height"]
    # Fixed: still on screen after scrolling to the bottom.
    page.evaluate("window.scrollTo(0, document.body.scrollHeight)")
    box2 = stop.bounding_box()
    assert box2["y"] + box2["height"] <= vw["height"]
    page.evaluate("window.scrollTo(0, 0)")


def launch(p):
    """Debian's chromium, headless, with a fresh profile."""
    ctx = p.chromium.launch_persistent_context(
        tempfile.mkdtemp(prefix="pneuwrex-chromium-"),
        executable_path=CHROMIUM,
        headless=True,
        args=ARGS,
        viewport={"width": VIEWPORTS[0][0], "height": VIEWPORTS[0][1]},
    )
    ctx.set_default_timeout(10_000)
    return ctx
