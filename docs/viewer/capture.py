"""Regenerate the PNG frames in this folder: the demo in ``warpwave view``, captured by Debian's
headless chromium (SwiftShader WebGL) through playwright.

    python docs/viewer/capture.py [OUT_DIR]        # default: this folder

Needs the ``view`` and ``test`` extras and ``chromium-headless-shell`` (``apt-get install``).
"""
from __future__ import annotations

import shutil
import sys
import time
from pathlib import Path

import warp as wp

from warpwave.viewer import demo_inputs, view

ARGS = ["--enable-unsafe-swiftshader", "--use-gl=angle", "--use-angle=swiftshader"]


def main(out: Path) -> None:
    from playwright.sync_api import sync_playwright

    wp.config.quiet = True
    v = view(**demo_inputs(), port=8095, max_fps=12, playing=False)
    exe = shutil.which("chromium-headless-shell") or shutil.which("chromium")
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=exe, args=ARGS)
            page = browser.new_page(viewport={"width": 1280, "height": 560})
            page.goto(v.url + "/?fixedDpr=1")
            page.get_by_role("button", name="Play").wait_for(timeout=60_000)
            for close in page.locator(".mantine-Notification-closeButton").all():
                close.click()
            frame_box = page.locator('input[inputmode="decimal"]').first

            def choose(current: str, option: str) -> None:
                page.locator(f'input[role="combobox"][value="{current}"]').click()
                page.get_by_role("option", name=option, exact=True).click()

            def shot(frame: int, name: str) -> None:
                frame_box.fill(str(frame))
                frame_box.press("Enter")
                end = time.monotonic() + 30
                while (v.stats()["frame"] != frame or v.stats()["planning"]) and time.monotonic() < end:
                    time.sleep(0.05)
                time.sleep(1.5)
                page.screenshot(path=str(out / f"{name}.png"))

            shot(56, "smile")                        # frames of warpwave.demo's 240-frame performance
            shot(177, "jaw-open")
            choose("global", "local")
            shot(177, "jaw-open-local-details")
            choose("off", "reference")
            shot(177, "jaw-open-error-vs-ict")
            browser.close()
    finally:
        v.stop()


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent)
