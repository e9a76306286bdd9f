"""Render a calibration report in a real headless browser and save a screenshot.

    .venv/bin/python scripts/report_screenshot.py REPORT_DIR/index.html [-o shot.png] [--width 1100] [--height 6000]

Uses Debian's ``chromium`` (or ``chromium-browser`` / ``google-chrome``) in headless mode:
``chromium --headless --screenshot=shot.png --window-size=W,H file:///.../index.html``. Prints the
path of the screenshot and the fraction of its pixels that are not page background (a page
whose images failed to load is nearly all white). Exit status 0 on success, 2 when no browser
is installed or it wrote nothing.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

BROWSERS = ("chromium", "chromium-browser", "google-chrome")


def find_browser() -> str | None:
    """Path of the first headless-capable browser found on PATH, or None."""
    for b in BROWSERS:
        p = shutil.which(b)
        if p:
            return p
    return None


def screenshot(index: str | Path, out: str | Path, width: int = 1100, height: int = 6000,
               timeout_s: float = 120.0) -> Path:
    """Screenshot of ``index`` (an HTML file) at ``width`` x ``height`` CSS pixels.

    Raises
    ------
    FileNotFoundError
        No browser installed, or the page does not exist.
    RuntimeError
        The browser wrote no screenshot.
    """
    browser = find_browser()
    if browser is None:
        raise FileNotFoundError("no headless browser (chromium) installed")
    index = Path(index).resolve()
    if not index.is_file():
        raise FileNotFoundError(f"no such page: {index}")
    out = Path(out).resolve()
    out.unlink(missing_ok=True)
    cmd = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
           f"--window-size={int(width)},{int(height)}", f"--screenshot={out}", index.as_uri()]
    subprocess.run(cmd, capture_output=True, timeout=timeout_s, check=False)
    if not out.is_file() or out.stat().st_size == 0:
        raise RuntimeError(f"{Path(browser).name} wrote no screenshot ({' '.join(cmd)})")
    return out


def ink_fraction(png: str | Path) -> float:
    """Fraction of the screenshot's pixels darker than 245 (grey): how much the page shows."""
    import cv2

    img = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
    return float((img < 245).mean()) if img is not None else 0.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("index", help="the report's index.html")
    ap.add_argument("-o", "--output", default="report_screenshot.png", help="PNG to write")
    ap.add_argument("--width", type=int, default=1100, help="window width, CSS px (default 1100)")
    ap.add_argument("--height", type=int, default=6000, help="window height, CSS px (default 6000)")
    a = ap.parse_args(argv)
    try:
        p = screenshot(a.index, a.output, width=a.width, height=a.height)
    except (FileNotFoundError, RuntimeError) as e:
        print(f"report_screenshot: {e}", file=sys.stderr)
        return 2
    print(f"{p}: {100 * ink_fraction(p):.1f} % of the pixels are not page background")
    return 0


if __name__ == "__main__":
    sys.exit(main())
