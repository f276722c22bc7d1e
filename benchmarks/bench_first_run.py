"""First run after a fresh install: how long the first `robotrack track` and `grains` take.

``python benchmarks/bench_first_run.py [--ref REF ...] [--json PATH]``

For each git ref (default: the working tree's HEAD) the repository is cloned into a temporary
folder, a new virtual environment is made there and the package installed with
``pip install -e .`` (timed apart: it is the install), then, in that fresh install, the first
and the second run of

* ``robotrack track`` on the bundled 67-frame clip ``hb0cm_f6Hz_B4mT_t1.avi``, and
* ``robotrack grains`` on the bundled 50-frame laser clip with its box and reference

are timed (wall clock, whole process, default options: figures drawn), and a third run with
``--no-figures`` (the stage's own speed, without the figures, which differ between versions).
The refs are measured interleaved (installs, then the
first runs, then the second runs) so that a change of the machine's load affects them alike.
Nothing the first run could reuse exists before it: a clone has no ``__pycache__`` and no
compiled-kernel cache. Prints a table and writes JSON.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TRACK = ["track", "sample_videos/hb0cm_f6Hz_B4mT_t1.avi", "--px-per-mm", "6", "--fps", "100"]
GRAINS = [
    "grains", "sample_videos/laser_hb1cm_f6Hz_B4mT_t1_z0mm.avi", "--px-per-mm", "12",
    "--fps", "100", "--roi", "23.5", "7.5", "33.5", "17.5",
    "--reference", "sample_videos/laser_settled_reference.avi",
]  # fmt: skip


def _run(cmd: list[str], cwd: Path, env: dict[str, str] | None = None) -> float:
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed in {cwd}:\n{done.stderr[-2000:]}")
    return wall


def _install(ref: str, root: Path) -> tuple[Path, float]:
    tree = root / ref.replace("/", "_")
    subprocess.run(["git", "clone", "-q", "--no-local", str(REPO), str(tree)], check=True)
    subprocess.run(["git", "-C", str(tree), "checkout", "-q", ref], check=True)
    # the working tree's bundled samples are the same in every ref measured
    _run([sys.executable, "-m", "venv", ".venv"], tree)
    wall = _run([str(tree / ".venv/bin/pip"), "install", "-q", "-e", "."], tree)
    return tree, wall


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", action="append", default=None, help="git ref (repeatable)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    refs = args.ref or ["HEAD"]
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    results: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="robotrack-first-run-") as tmp:
        root = Path(tmp)
        trees = {}
        for ref in refs:
            trees[ref], wall = _install(ref, root)
            results[ref] = {"install_s": wall}
        for label, extra in (("first", []), ("second", []), ("nofig", ["--no-figures"])):
            for ref in refs:
                exe = str(trees[ref] / ".venv/bin/robotrack")
                for name, cmd in (("track", TRACK), ("grains", GRAINS)):
                    out = root / f"out_{name}_{label}_{ref.replace('/', '_')}"
                    results[ref][f"{name}_{label}_s"] = _run(
                        [exe, *cmd, "--out", str(out), *extra], trees[ref], env
                    )
        shutil.rmtree(root, ignore_errors=True)
    print(f"{'ref':<12} {'install':>8} {'track 1st':>10} {'track 2nd':>10} {'no fig':>7} "
          f"{'grains 1st':>11} {'grains 2nd':>11} {'no fig':>7}  (s, wall)")  # fmt: skip
    for ref, r in results.items():
        print(f"{ref:<12} {r['install_s']:8.1f} {r['track_first_s']:10.1f} "
              f"{r['track_second_s']:10.1f} {r['track_nofig_s']:7.1f} "
              f"{r['grains_first_s']:11.1f} {r['grains_second_s']:11.1f} "
              f"{r['grains_nofig_s']:7.1f}")  # fmt: skip
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({
            "benchmark": "first_run",
            "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                        "platform": platform.platform(),
                        "load_average_at_end": list(os.getloadavg())},
            "commands": {"track": TRACK, "grains": GRAINS},
            "results": results,
        }, indent=1))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
