"""Fault injection: kill a run at random moments and check every kill resumes to the uninterrupted result.

Runs ``gps run EXPERIMENT`` once uninterrupted (the reference), then ``--kills`` times again, each
killed with SIGKILL, SIGINT or SIGTERM at a moment drawn uniformly over the run's wall time
(start-up and iteration 0 included) from an RNG seeded by ``--seed``: the RNG draws the signal
and a fraction of the run, scaled by the shortest uninterrupted wall time seen so far (the
reference's, or that of a run the kill came too late for), so a busy machine during the
reference does not push the kills past the end. Each killed run is then
recovered — ``gps resume RUN_DIR`` if its ``config.json`` was written, else ``gps run`` again
into the same folder — to completion, and compared with the reference: ``metrics.jsonl``
without the wall-clock ``seconds`` (as the resume tests compare), and the final checkpoint
(``state.npz`` arrays bit for bit, ``state.json``, and every other file byte for byte).

For SIGINT and SIGTERM it also checks the clean exit: status 130 or 143, one line on stderr
(besides the iterations' ``gps: warning:`` lines) whose count of completed iterations is the one
on disk, and no temporary file left behind.

Last, the reference is run once more, uninterrupted: if that differs, the run is not
deterministic or the code changed while the benchmark ran (run it from a quiet checkout), and
the comparisons say nothing.

Prints one line per kill and a summary; exits 1 if any kill was not recoverable, not
identical or not clean, or if the repeated reference differs.

Usage: python benchmarks/bench_fault_injection.py [--experiment experiments/arm_reach]
       [--iterations 4] [--kills 30] [--seed 0] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gps.io import is_temporary  # noqa: E402

SIGNALS = (signal.SIGKILL, signal.SIGINT, signal.SIGTERM)
CLEAN_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}


def gps_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "gps.cli", "--quiet", *args]


def environment() -> dict[str, str]:
    return {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "PYTHONPATH": str(ROOT)}


def run_to_end(command: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(command, cwd=ROOT, env=environment(), capture_output=True, text=True)


def metrics_without_seconds(run_dir: Path) -> list[dict]:
    path = run_dir / "metrics.jsonl"
    if not path.is_file():
        return []
    records = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return [{key: value for key, value in record.items() if key != "seconds"} for record in records]


def final_checkpoint(run_dir: Path) -> dict[str, object]:
    """The last checkpoint folder's contents: arrays of ``state.npz``, parsed ``state.json``, other files' bytes."""
    folders = sorted(p for p in (run_dir / "checkpoints").glob("iteration_*") if not is_temporary(p.name))
    if not folders:
        return {}
    folder = folders[-1]
    contents: dict[str, object] = {"name": folder.name}
    for path in sorted(folder.iterdir()):
        if path.name == "state.npz":
            with np.load(path, allow_pickle=False) as archive:
                contents[path.name] = {key: archive[key] for key in archive.files}
        elif path.name == "state.json":
            contents[path.name] = json.loads(path.read_text())
        else:
            contents[path.name] = path.read_bytes()
    return contents


def same_checkpoint(a: dict, b: dict) -> bool:
    if a.keys() != b.keys():
        return False
    for key, value in a.items():
        if key == "state.npz":
            other = b[key]
            if value.keys() != other.keys() or any(
                    value[k].dtype != other[k].dtype or value[k].shape != other[k].shape
                    or value[k].tobytes() != other[k].tobytes() for k in value):
                return False
        elif value != b[key]:
            return False
    return True


def temporaries(run_dir: Path) -> list[Path]:
    return [p for p in run_dir.rglob("*") if is_temporary(p.name)] if run_dir.is_dir() else []


@dataclass
class Kill:
    """What one injected fault did and whether the run came back identical."""

    number: int
    signal_number: int
    at: float
    exit_code: int | None = None
    wall: float = 0.0  # seconds until the killed process exited
    completed: int = 0
    clean: bool = True
    note: str = ""
    recovery: str = ""
    recovered: bool = False
    identical: bool = False

    def line(self, duration: float) -> str:
        name = signal.Signals(self.signal_number).name
        exit_text = "exit 0 (the run had finished)" if self.exit_code == 0 else f"exit {self.exit_code}"
        return (f"kill {self.number:3d}: {name:7s} at {self.at:6.2f} s of {duration:.2f} s, {exit_text}, "
                f"{self.completed} iteration(s) completed; clean {'yes' if self.clean else 'NO'}; resumable "
                f"{'yes' if self.recovered else 'NO'} ({self.recovery}); identical "
                f"{'yes' if self.identical else 'NO'}" + (f"; {self.note}" if self.note else ""))


def check_clean_exit(kill: Kill, run_dir: Path, stderr: str) -> None:
    """SIGINT/SIGTERM that gps handled: the right status, one true line, no temporaries."""
    lines = [line for line in stderr.strip().splitlines() if not line.startswith("gps: warning: ")]
    # Death by the signal itself (-N here, 128 + N to a shell) counts as clean when the line is
    # there: Python can re-raise SIGINT at exit after a KeyboardInterrupt met inside an import.
    if kill.exit_code not in (CLEAN_EXIT[kill.signal_number], -kill.signal_number):
        kill.clean, kill.note = False, f"expected exit {CLEAN_EXIT[kill.signal_number]}: {stderr.strip()[-200:]!r}"
        return
    if not lines and kill.exit_code == -kill.signal_number and not run_dir.exists():
        kill.note = "killed during interpreter start-up, before gps installed its handlers"
        return
    if len(lines) != 1:
        kill.clean, kill.note = False, f"expected one line on stderr, got {stderr.strip()[-300:]!r}"
        return
    message = lines[0]
    saved = re.search(r"(\d+) completed iterations? (is|are) saved", message)
    if saved:
        truthful = int(saved.group(1)) == kill.completed
    elif "no iteration completed" in message:
        truthful = kill.completed == 0 and (run_dir / "config.json").is_file()
    elif "before anything was written" in message:
        truthful = not (run_dir / "config.json").exists()
    else:
        truthful = False
    if not truthful:
        kill.clean, kill.note = False, f"untrue message {message!r} ({kill.completed} on disk)"
    elif temporaries(run_dir):
        kill.clean, kill.note = False, f"temporaries left: {[str(p) for p in temporaries(run_dir)]}"


def inject(kill: Kill, run_command: list[str], run_dir: Path, reference: tuple[list, dict]) -> None:
    started = time.perf_counter()
    process = subprocess.Popen(run_command, cwd=ROOT, env=environment(), stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True)
    time.sleep(max(0.0, kill.at - (time.perf_counter() - started)))
    if process.poll() is None:
        process.send_signal(kill.signal_number)
    _, stderr = process.communicate()
    kill.exit_code, kill.wall = process.returncode, time.perf_counter() - started
    kill.completed = len(metrics_without_seconds(run_dir))
    if kill.signal_number in CLEAN_EXIT and kill.exit_code != 0:
        check_clean_exit(kill, run_dir, stderr)
    if (run_dir / "config.json").is_file():
        kill.recovery, recovered = "resume", run_to_end(gps_command("resume", str(run_dir)))
    elif kill.exit_code == 0:
        kill.recovery, recovered = "none needed", None
    else:
        kill.recovery, recovered = "run again", run_to_end(run_command)
    kill.recovered = recovered is None or recovered.returncode == 0
    if not kill.recovered:
        kill.note = (kill.note + "; " if kill.note else "") + f"recovery failed: {recovered.stderr.strip()[-300:]!r}"
        return
    metrics, checkpoint = reference
    kill.identical = (metrics_without_seconds(run_dir) == metrics and same_checkpoint(final_checkpoint(run_dir),
                                                                                       checkpoint)
                      and not temporaries(run_dir))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiment", type=Path, default=ROOT / "experiments" / "arm_reach")
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--kills", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0, help="seeds the signals and kill times")
    parser.add_argument("--out", type=Path, default=None, help="folder for the runs (default: a temporary one, removed)")
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_fault_injection_"))
    out.mkdir(parents=True, exist_ok=True)
    experiment = args.experiment.resolve()

    def run_command(run_dir: Path) -> list[str]:
        return gps_command("run", str(experiment), "--iterations", str(args.iterations), "--out", str(run_dir))

    reference_dir = out / "reference"
    started = time.perf_counter()
    result = run_to_end(run_command(reference_dir))
    duration = time.perf_counter() - started
    if result.returncode != 0:
        print(f"the reference run failed (exit {result.returncode}): {result.stderr.strip()}")
        return 1
    reference = (metrics_without_seconds(reference_dir), final_checkpoint(reference_dir))
    first = json.loads((reference_dir / "metrics.jsonl").read_text().splitlines()[0])
    print(f"reference: {experiment.name}, {args.iterations} iterations in {duration:.2f} s "
          f"(iteration 0 took {first['seconds']['total']:.2f} s after start-up); {args.kills} kills, seed {args.seed}")

    rng = random.Random(args.seed)
    kills = []
    for number in range(args.kills):
        kill = Kill(number, rng.choice(SIGNALS), rng.random() * duration)
        run_dir = out / f"kill{number:03d}"
        inject(kill, run_command(run_dir), run_dir, reference)
        print(kill.line(duration), flush=True)
        if kill.exit_code == 0:  # the kill came too late: this run's wall time is a better estimate
            duration = min(duration, kill.wall)
        kills.append(kill)
        if kill.recovered and kill.identical and kill.clean:
            shutil.rmtree(run_dir, ignore_errors=True)  # keep only the failures to inspect

    repeat_dir = out / "reference_repeat"
    repeated = run_to_end(run_command(repeat_dir))
    repeatable = (repeated.returncode == 0 and metrics_without_seconds(repeat_dir) == reference[0]
                  and same_checkpoint(final_checkpoint(repeat_dir), reference[1]))
    print(f"reference repeated uninterrupted: identical {'yes' if repeatable else 'NO (the comparisons are void)'}")

    failed = [k for k in kills if not (k.recovered and k.identical and k.clean)]
    by_signal = ", ".join(f"{signal.Signals(s).name} {sum(k.signal_number == s for k in kills)}" for s in SIGNALS)
    before_first = sum(k.completed == 0 and k.exit_code != 0 for k in kills)
    print(f"summary: {len(kills)} kills ({by_signal}); {before_first} before iteration 0 completed, "
          f"{sum(k.exit_code == 0 for k in kills)} after the run finished; "
          f"resumable {sum(k.recovered for k in kills)}/{len(kills)}, identical {sum(k.identical for k in kills)}/"
          f"{len(kills)}, clean SIGINT/SIGTERM exits {sum(k.clean for k in kills if k.signal_number in CLEAN_EXIT)}/"
          f"{sum(k.signal_number in CLEAN_EXIT for k in kills)}; "
          f"{'FAILED' if failed or not repeatable else 'all good'}")
    if args.out is None and not failed and repeatable:
        shutil.rmtree(out, ignore_errors=True)
    return 1 if failed or not repeatable else 0


if __name__ == "__main__":
    sys.exit(main())
