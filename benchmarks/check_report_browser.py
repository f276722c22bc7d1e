"""Render a batch's report.html in headless Chromium and check the screenshot.

Usage::

    python benchmarks/check_report_browser.py [REPORT_OR_OUT_DIR] [--png OUT.png]

Without an argument a tiny campaign (a few small renders from ``robotrack.synth``) is run
with ``robotrack batch`` into a temporary folder first. Chromium comes from Debian's packages
(``apt-get install -y chromium``). The check: every image the page references exists, the
browser writes a screenshot, and the screenshot is neither blank nor missing its figures
(enough non-white pixels, several distinct colours). Exit status 0 when all checks pass.
"""

from __future__ import annotations

import argparse
import html.parser
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
    "--virtual-time-budget=5000",
]


class _Images(html.parser.HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.srcs: list[str] = []
        self.external: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for name, value in attrs:
            if name in ("src", "href") and value:
                if value.startswith(("http:", "https:", "//")):
                    self.external.append(value)
                elif tag == "img":
                    self.srcs.append(value)


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        found = shutil.which(name)
        if found:
            return found
    sys.exit("chromium not found: apt-get update && apt-get install -y chromium")


def _demo_campaign(folder: Path) -> Path:
    """Render a few tiny recordings and run `robotrack batch` on them; returns report.html."""
    from robotrack import synth

    rec = folder / "rec"
    rec.mkdir(parents=True)
    lines = ["path,kind,h_b_cm,f_Hz,B_mT,trial,plane_mm,fps,px_per_mm,roi_mm,reference"]
    for h_b in (0, 1):
        for b_mT in (3, 4):
            for trial in (1, 2):
                name = f"hb{h_b}_B{b_mT}_t{trial}.tif"
                result = synth.render_robot(
                    width=320, height=176, n_frames=80, fps=100.0, px_per_mm=5.0, f_hz=5.0,
                    amplitude_mm=2.0 + 0.5 * b_mT - 0.5 * h_b, speed_mm_s=12.0 - 4 * h_b,
                    wavelength_mm=40.0, seed=100 * h_b + 10 * b_mT + trial,
                )  # fmt: skip
                synth.write_synth(result, rec / name)
                lines.append(f"rec/{name},backlit,{h_b},5,{b_mT},{trial},0,100,5,,")
    manifest = folder / "manifest.csv"
    manifest.write_text("\n".join(lines) + "\n")
    out = folder / "out"
    exe = Path(sys.executable).with_name("robotrack")
    subprocess.run([str(exe), "batch", str(manifest), "--out", str(out), "-j", "2"], check=False)
    return out / "report.html"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("report", nargs="?", type=Path, help="report.html or a batch --out folder")
    parser.add_argument("--png", type=Path, default=None, help="screenshot path")
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--height", type=int, default=2400)
    args = parser.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="robotrack_report_"))
    report = args.report
    if report is None:
        report = _demo_campaign(tmp / "campaign")
    elif report.is_dir():
        report = report / "report.html"
    report = report.resolve()
    if not report.is_file():
        print(f"FAIL: no report at {report}")
        return 1
    png = (args.png or tmp / "report.png").resolve()

    checks: list[tuple[str, bool, str]] = []
    parser_ = _Images()
    parser_.feed(report.read_text(encoding="utf-8"))
    missing = [s for s in parser_.srcs if not (report.parent / s).is_file()]
    checks.append(("images referenced", bool(parser_.srcs), f"{len(parser_.srcs)} <img>"))
    checks.append(("images exist", not missing, ", ".join(missing) or "all found"))
    checks.append(
        ("no external assets", not parser_.external, ", ".join(parser_.external) or "none")
    )

    profile = tempfile.mkdtemp(prefix="robotrack_chromium_")
    cmd = [
        _chromium(),
        *FLAGS,
        f"--user-data-dir={profile}",
        f"--screenshot={png}",
        f"--window-size={args.width},{args.height}",
        report.as_uri(),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    shutil.rmtree(profile, ignore_errors=True)
    ok_png = png.is_file() and png.stat().st_size > 0
    checks.append(("chromium screenshot", ok_png, f"exit {proc.returncode}, {png}"))
    if ok_png:
        import matplotlib.image as mpimg

        img = np.asarray(mpimg.imread(png))[..., :3]
        grey = img.mean(axis=2)
        inked = float((grey < 0.9).mean())
        colours = len(np.unique((img * 15).round().reshape(-1, 3), axis=0))
        checks.append(("page not blank", inked > 0.02, f"{100 * inked:.1f} % non-white pixels"))
        checks.append(("figures drawn", colours > 40, f"{colours} distinct colours (quantised)"))
        checks.append(("size", img.shape[:2] == (args.height, args.width), f"{img.shape[:2]}"))

    width = max(len(c[0]) for c in checks)
    for name, ok, detail in checks:
        print(f"{'PASS' if ok else 'FAIL'}  {name:<{width}}  {detail}")
    print(f"report:     {report}")
    print(f"screenshot: {png}")
    return 0 if all(ok for _, ok, _ in checks) else 1


if __name__ == "__main__":
    sys.exit(main())
