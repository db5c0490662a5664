"""Replay of the bad inputs of the hardening pass: what each command does with them.

Usage::

    python benchmarks/bench_hardening.py [--only SUBSTRING] [--markdown]

Every case runs ``python -m bayesmuscle ...`` in a fresh sandbox folder (a
subprocess, as a user would) and the table shows: the input, the exit status
(0 ok, 1 analysis failed or not converged, 2 bad input), the first line of the
message (stderr, or the JSON error), and what was written or stored: files created
or changed in the sandbox besides the inputs, and rows added to a store. A case
passes when the exit status is the expected one and nothing is written where the
command must refuse. The script also prints the start-up of ``--help`` against
``python -c "import numpy"`` (the fastest of 3 runs each, in the same run).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import contextlib  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import shlex  # noqa: E402
import sqlite3  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from bayesmuscle.model import ModeParameters  # noqa: E402
from bayesmuscle.recording import write_tap_csv  # noqa: E402
from bayesmuscle.simulate import simulate_tap  # noqa: E402

TIMEOUT_S = 300.0


@dataclass
class Case:
    """One bad input: how to prepare it, the command, and the exit status expected.

    ``argv`` gives the arguments of ``bayesmuscle``; with ``shell`` its first item is
    a bash command line instead (for ``<(...)``), with ``python`` they are the
    arguments of ``python -c PYTHON`` (a driver that provokes what a plain command
    cannot, e.g. a full disk). ``report`` adds what the table should show of the
    sandbox afterwards (a stored note, a cell of a CSV).
    """

    label: str
    argv: Callable[[Path], list[str]]
    expect: int
    setup: Callable[[Path], None] | None = None
    stdin: Callable[[Path], bytes] | None = None
    shell: bool = False
    python: str | None = None
    report: Callable[[Path], str] | None = None


# ------------------------------------------------------------------ inputs
def _tap(folder: Path, name: str, beta: float = 1.03, f_hz: float = 15.0, seed: int = 1) -> Path:
    rec = simulate_tap(ModeParameters.from_decrement(beta, f_hz), snr_db=30, rng=seed)
    return write_tap_csv(rec, folder / name)


def _taps(folder: Path) -> None:
    for i in range(3):
        _tap(folder, f"relaxed_{i}.csv", 1.0, 15.0, seed=10 + i)
        _tap(folder, f"tensed_{i}.csv", 0.6, 20.0, seed=20 + i)


def _absolute_times(folder: Path) -> None:
    rec = simulate_tap(ModeParameters.from_decrement(1.03, 15.0), snr_db=30, rng=1)
    t_s = rec.time_s + 1000.0
    rows = "".join(
        f"{float(t)!r},{float(a)!r}\n" for t, a in zip(t_s, rec.acceleration_m_s2, strict=True)
    )
    (folder / "abs.csv").write_text("time_s,acceleration_m_s2\n" + rows)


def _huge_value(folder: Path) -> None:
    lines = _tap(folder, "t.csv").read_text().splitlines()
    lines[40] = lines[40].split(",")[0] + ",1e300"
    (folder / "huge.csv").write_text("\n".join(lines) + "\n")


def _fifo(folder: Path) -> None:
    os.mkfifo(folder / "fifo.csv")


def _files(folder: Path) -> None:
    _taps(folder)
    (folder / "a_file").write_text("x\n")
    (folder / "a_dir").mkdir()


def _passwd(folder: Path) -> None:
    (folder / "passwd").write_text("root:x:0:0:root:/root:/bin/bash\n")


def _big_file(folder: Path) -> None:
    n = 2_000_000
    t = np.arange(n) / 20_000.0
    a = np.sin(2 * np.pi * 15.0 * t) * np.exp(-3.0 * t) + 1e-3 * np.cos(7.0 * t)
    np.savetxt(
        folder / "big.csv",
        np.column_stack([t, a]),
        fmt="%.9g",
        delimiter=",",
        header="time_s,acceleration_m_s2",
        comments="",
    )


def _store(folder: Path, analysed: bool = True, subject: str = "S01", notes: str = "") -> None:
    """A store ``s.db`` with one session of 3 + 3 taps (analysed with a short run)."""
    import dataclasses

    from bayesmuscle import store
    from bayesmuscle.inference.state import STATE_SAMPLER_CONFIG

    _taps(folder)
    store.init_store(folder / "s.db")
    quick = dataclasses.replace(STATE_SAMPLER_CONFIG, n_warmup=50, n_steps=100, max_steps=100)
    store.add_session(
        folder / "s.db",
        subject,
        "biceps",
        "2024-05-01T09:30",
        side="L",
        relaxed=[str(folder / r) for r in R],
        tensed=[str(folder / t) for t in T] if analysed else [],
        notes=notes or None,
        config=quick,
    )


def _store_and_new_taps(folder: Path) -> None:
    """:func:`_store` without the tensed taps, plus taps not stored (``new_*.csv``)."""
    _store(folder, analysed=False)
    for i in range(3):
        _tap(folder, f"new_relaxed_{i}.csv", 1.0, 15.0, seed=30 + i)
        _tap(folder, f"new_tensed_{i}.csv", 0.6, 20.0, seed=40 + i)


def _words(text: str) -> list[str]:
    return shlex.split(text)


NEW_R = [f"new_relaxed_{i}.csv" for i in range(3)]
NEW_T = [f"new_tensed_{i}.csv" for i in range(3)]


def _renamed_store(folder: Path) -> None:
    _store(folder)
    (folder / "s.db").rename(folder / "renamed.db")
    (folder / "s_posteriors").rename(folder / "renamed_posteriors")


def _noted_store(folder: Path) -> None:
    _store(folder, analysed=False, notes="warm-up before the test")


def _formula_store(folder: Path) -> None:
    _store(folder, subject="=1+cmd|' /C calc'!A0")


def _stale_pending(folder: Path) -> None:
    _store(folder, analysed=False)
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    (folder / "s_posteriors").mkdir(exist_ok=True)
    name = f".pending-{'a' * 32}-{dead}-{platform.node()}.nc"
    (folder / "s_posteriors" / name).write_bytes(b"x")


def _notes(folder: Path) -> str:
    with contextlib.closing(sqlite3.connect(folder / "s.db")) as conn:
        (notes,) = conn.execute("SELECT notes FROM sessions").fetchone()
    return "notes " + " | ".join(notes.split("\n"))


def _first_subject(folder: Path) -> str:
    with open(folder / "out.csv", newline="") as fh:
        return "subject cell " + repr(next(csv.DictReader(fh))["subject"])


def _pending_left(folder: Path) -> str:
    left = [p for p in (folder / "s_posteriors").iterdir() if p.name.startswith(".pending")]
    return f"{len(left)} pending file(s) left"


def _passwd_manifest(folder: Path) -> None:
    (folder / "data").mkdir()
    _passwd(folder / "data")
    lines = [
        "subject,muscle,side,session,state,file",
        "S01,biceps,L,2024-05-01,relaxed,/etc/passwd",
        "S01,biceps,L,2024-05-01,tensed,passwd",
    ]
    (folder / "data" / "MANIFEST.csv").write_text("\n".join(lines) + "\n")


def _results_echo(folder: Path) -> str:
    text = (folder / "o" / "results.csv").read_text()
    return "results.csv quotes the file: " + ("YES" if "root:x" in text else "no")


def _fast_filter(folder: Path) -> None:
    rec = simulate_tap(
        ModeParameters.from_decrement(1.0, 15.0),
        snr_db=30,
        rng=2,
        fs_hz=20_000.0,
        duration_s=5.0,
    )
    write_tap_csv(rec, folder / "fast.csv")


#: Runs the command line with the free disk space reported as 1 kB (a full disk).
_FULL_DISK = (
    "import sys\n"
    "from collections import namedtuple\n"
    "import bayesmuscle._io as io\n"
    "usage = namedtuple('U', 'total used free')(10**9, 10**9, 1000)\n"
    "io.shutil.disk_usage = lambda p: usage\n"
    "from bayesmuscle.cli import main\n"
    "sys.exit(main(sys.argv[1:]))\n"
)
#: A batch driver: one local worker busy for 10 minutes (the worker's pid printed).
_DRIVER = (
    "import os, time\n"
    "from bayesmuscle._parallel import local_pool\n"
    "from bayesmuscle.batch.executors import _init_worker\n"
    "if __name__ == '__main__':\n"
    "    with local_pool(1, 'spawn', _init_worker) as pool:\n"
    "        print(pool.submit(os.getpid).result(), flush=True)\n"
    "        pool.submit(time.sleep, 600)\n"
    "        time.sleep(600)\n"
)
#: Kills the driver with SIGKILL; exit 0 if its worker exits within a minute.
_ORPHAN = (
    "import os, signal, subprocess, sys, time\n"
    f"driver = subprocess.Popen([sys.executable, '-c', {_DRIVER!r}], stdout=subprocess.PIPE,"
    " text=True)\n"
    "worker = int(driver.stdout.readline())\n"
    "driver.send_signal(signal.SIGKILL)\n"
    "driver.wait()\n"
    "t0 = time.monotonic()\n"
    "def alive():\n"
    "    try:\n"
    "        os.kill(worker, 0)\n"
    "    except ProcessLookupError:\n"
    "        return False\n"
    "    return open(f'/proc/{worker}/stat').read().split(') ')[-1].split()[0] != 'Z'\n"
    "while alive() and time.monotonic() - t0 < 60:\n"
    "    time.sleep(0.1)\n"
    "if alive():\n"
    "    print('the worker outlived its driver', file=sys.stderr)\n"
    "    os.kill(worker, 9)\n"
    "    sys.exit(1)\n"
    "print(f'the worker exited {time.monotonic() - t0:.1f} s after its driver was killed',"
    " file=sys.stderr)\n"
)


R = [f"relaxed_{i}.csv" for i in range(3)]
T = [f"tensed_{i}.csv" for i in range(3)]


def _state(*extra: str) -> Callable[[Path], list[str]]:
    return lambda d: ["state", "--relaxed", *R, "--tensed", *T, "--no-loo", *extra]


CASES = [
    Case(
        "taps: time axis +1000 s (absolute times)",
        lambda d: ["taps", "abs.csv"],
        0,
        _absolute_times,
    ),
    Case(
        "state: a relaxed file given twice",
        lambda d: ["state", "--relaxed", *R, R[0], "--tensed", *T, "--no-loo"],
        0,
        _taps,
    ),
    Case(
        "state: a file both relaxed and tensed",
        lambda d: ["state", "--relaxed", *R, "--tensed", *T, R[0], "--no-loo"],
        2,
        _taps,
    ),
    Case("taps: a FIFO nobody writes to", lambda d: ["taps", "fifo.csv"], 1, _fifo),
    Case("taps: /dev/zero", lambda d: ["taps", "/dev/zero"], 1),
    Case("taps: /etc/passwd-like file", lambda d: ["taps", "passwd"], 1, _passwd),
    Case("taps: an acceleration of 1e300", lambda d: ["taps", "huge.csv"], 1, _huge_value),
    Case(
        "taps: --tap-ms 1e308", lambda d: ["taps", "relaxed_0.csv", "--tap-ms", "1e308"], 2, _taps
    ),
    Case("taps: --seed 2^63", lambda d: ["taps", "relaxed_0.csv", "--seed", str(2**63)], 2, _taps),
    Case(
        "taps: --json error object",
        lambda d: ["taps", "relaxed_0.csv", "--tap-ms", "-1", "--json"],
        2,
        _taps,
    ),
    Case("state: --save DIR", _state("--save", "a_dir"), 2, _files),
    Case("state: --save FILE/x.nc", _state("--save", "a_file/x.nc"), 2, _files),
    Case("state: --plot x.docx", _state("--plot", "x.docx"), 2, _files),
    Case(
        "filter: --track FILE/x.csv",
        lambda d: ["filter", "relaxed_0.csv", "--track", "a_file/x.csv"],
        2,
        _files,
    ),
    Case(
        "filter: --plot out/", lambda d: ["filter", "relaxed_0.csv", "--plot", "out/"], 2, _files
    ),
    Case("batch: --out FILE", lambda d: ["batch", "a_file", "--out", "a_file"], 2, _files),
    Case(
        "batch: --workers 0",
        lambda d: ["batch", "a_file", "--out", "o", "--workers", "0"],
        2,
        _files,
    ),
    Case("simulate: --out FILE", lambda d: ["simulate", "--out", "a_file"], 2, _files),
    Case("simulate: --fs-hz 100", lambda d: ["simulate", "--out", "s", "--fs-hz", "100"], 2),
    Case("simulate: --snr-db nan", lambda d: ["simulate", "--out", "s", "--snr-db", "nan"], 2),
    Case("simulate: --pi-t inf", lambda d: ["simulate", "--out", "s", "--pi-t", "inf"], 2),
    Case(
        "simulate: --f0-hz 100 (beyond 60 Hz)",
        lambda d: ["simulate", "--out", "s", "--f0-hz", "100"],
        2,
    ),
    Case(
        "figure: --pi-t inf",
        lambda d: ["figure", "tension-surface", "--pi-t", "inf", "-o", "f.png"],
        2,
    ),
    Case("figure: -o out/", lambda d: ["figure", "universal-curve", "-o", "out/"], 2),
    Case("demo: --workers 0", lambda d: ["demo", "--workers", "0", "--out", "d"], 2),
    Case(
        "db export: to /dev/null (a device)",
        lambda d: ["db", "export", "--db", "x.db", "/dev/null"],
        2,
    ),
    Case(
        "db add: a tap from <(cat FILE)",
        lambda d: [
            "bayesmuscle db add --db s.db --subject "
            "S02 --muscle m --session 2024-05-02 --relaxed <(cat new_relaxed_0.csv)"
        ],
        0,
        _store_and_new_taps,
        shell=True,
    ),
    Case(
        "db add: a tap from /dev/stdin",
        lambda d: [
            "db",
            "add",
            "--db",
            "s.db",
            "--subject",
            "S02",
            "--muscle",
            "m",
            "--session",
            "2024-05-02",
            "--relaxed",
            "/dev/stdin",
        ],
        0,
        _store_and_new_taps,
        stdin=lambda d: (d / "new_tensed_0.csv").read_bytes(),
    ),
    Case(
        "db add: --seed 2^63",
        lambda d: _words(
            f"db add --db s.db --subject S02 --muscle m --session 2024-05-02 "
            f"--relaxed {' '.join(NEW_R)} --tensed {' '.join(NEW_T)} "
            f"--seed {2**63}"
        ),
        2,
        _store_and_new_taps,
    ),
    Case(
        "db add: disk full (1 kB free, simulated)",
        lambda d: _words(
            f"db add --db s.db --subject S02 --muscle m --session 2024-05-02 "
            f"--relaxed {' '.join(NEW_R)} --tensed {' '.join(NEW_T)}"
        ),
        2,
        _store_and_new_taps,
        python=_FULL_DISK,
    ),
    Case(
        "db check: store renamed with its folder",
        lambda d: ["db", "check", "--db", "renamed.db"],
        0,
        _renamed_store,
    ),
    Case(
        "db add: a note that is part of another",
        lambda d: [
            "db",
            "add",
            "--db",
            "s.db",
            "--subject",
            "S01",
            "--muscle",
            "biceps",
            "--side",
            "L",
            "--session",
            "2024-05-01T09:30",
            "--relaxed",
            R[0],
            "--notes",
            "warm-up",
        ],
        0,
        _noted_store,
        report=_notes,
    ),
    Case(
        "db check --repair: a killed add's .pending file",
        lambda d: ["db", "check", "--db", "s.db", "--repair"],
        0,
        _stale_pending,
        report=_pending_left,
    ),
    Case(
        "db export: subject =1+cmd|' /C calc'!A0",
        lambda d: ["db", "export", "--db", "s.db", "out.csv"],
        0,
        _formula_store,
        report=_first_subject,
    ),
    Case(
        "batch --root: manifest names /etc/passwd",
        lambda d: ["batch", "data/MANIFEST.csv", "--out", "o", "--root", "data"],
        2,
        _passwd_manifest,
    ),
    Case(
        "batch: manifest names /etc/passwd (no --root)",
        lambda d: ["batch", "data/MANIFEST.csv", "--out", "o", "--workers", "1", "--no-progress"],
        1,
        _passwd_manifest,
        report=_results_echo,
    ),
    Case("batch: driver killed with SIGKILL", lambda d: [], 0, python=_ORPHAN),
    Case("filter: 20 kHz, 100,000 samples", lambda d: ["filter", "fast.csv"], 0, _fast_filter),
]


# ------------------------------------------------------------------ running
def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    out = {}
    for p in folder.rglob("*"):
        if p.is_file() and not p.is_fifo():
            st = p.stat()
            out[str(p.relative_to(folder))] = (st.st_size, st.st_mtime_ns)
    return out


def _is_store(name: str) -> bool:
    """The store's own files (its rows are counted instead)."""
    return name.endswith((".db", ".db-wal", ".db-shm")) or "_posteriors" in name


def _store_rows(folder: Path) -> int:
    total = 0
    for db in folder.glob("*.db"):
        try:
            with contextlib.closing(sqlite3.connect(db)) as conn:
                tables = [
                    r[0]
                    for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")
                ]
                total += sum(
                    conn.execute(f"SELECT count(*) FROM {t}").fetchone()[0] for t in tables
                )
        except sqlite3.Error:
            continue
    return total


def _first_line(stdout: str, stderr: str) -> str:
    try:
        err = json.loads(stdout).get("error")
        if isinstance(err, dict):
            return f"JSON error: {err['source']}: {err['problem']}"
    except (ValueError, AttributeError):
        pass
    for text in (stderr, stdout):
        for line in text.splitlines():
            if line.strip():
                return line.strip()
    return ""


def run_case(case: Case) -> dict:
    """Run one case in a sandbox; the row of the table."""
    with tempfile.TemporaryDirectory(prefix="bm-hardening-") as tmp:
        folder = Path(tmp)
        if case.setup:
            case.setup(folder)
        before, rows_before = _snapshot(folder), _store_rows(folder)
        argv = case.argv(folder)
        if case.shell:
            cmd = [
                "bash",
                "-c",
                argv[0].replace("bayesmuscle", f"{sys.executable} -m bayesmuscle"),
            ]
        elif case.python is not None:
            cmd = [sys.executable, "-c", case.python, *argv]
        else:
            cmd = [sys.executable, "-m", "bayesmuscle", *argv]
        t0 = time.perf_counter()
        try:
            stdin = case.stdin(folder).decode() if case.stdin else None
            res = subprocess.run(
                cmd,
                cwd=folder,
                capture_output=True,
                text=True,
                timeout=TIMEOUT_S,
                check=False,
                input=stdin,
            )
            code, out, err = res.returncode, res.stdout, res.stderr
        except subprocess.TimeoutExpired:
            code, out, err = None, "", f"TIMEOUT after {TIMEOUT_S:.0f} s"
        elapsed = time.perf_counter() - t0
        after, rows_after = _snapshot(folder), _store_rows(folder)
        changed = sorted(k for k, v in after.items() if before.get(k) != v and not _is_store(k))
        extra = case.report(folder) if case.report else ""
    written = ", ".join(changed[:3]) + (" ..." if len(changed) > 3 else "") or "nothing"
    if rows_after != rows_before:
        written += f"; store rows {rows_before} -> {rows_after}"
    if extra:
        written += f"; {extra}"
    ok = case.expect < 0 or code == case.expect
    if case.expect == 2 and changed:
        ok = False
    return {
        "input": case.label,
        "exit": code,
        "message": _first_line(out, err)[:110],
        "written": written,
        "ok": ok,
        "s": elapsed,
    }


def startup(runs: int = 5) -> tuple[float, float, float]:
    """Fastest of ``runs``, interleaved: ``import numpy``, ``--help``, ``taps --help``."""
    commands = (
        ["-c", "import numpy"],
        ["-m", "bayesmuscle", "--help"],
        ["-m", "bayesmuscle", "taps", "--help"],
    )
    best = [float("inf")] * 3
    for _ in range(runs):
        for i, args in enumerate(commands):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, *args], capture_output=True, check=False)
            best[i] = min(best[i], time.perf_counter() - t0)
    return best[0], best[1], best[2]


#: Peak resident memory of this process [kB] (VmHWM: unlike ru_maxrss, not inherited
#: from the parent across fork and exec).
_PEAK = (
    "def peak():\n"
    "    for line in open('/proc/self/status'):\n"
    "        if line.startswith('VmHWM:'):\n"
    "            return int(line.split()[1])\n"
)
_READ_NEW = (
    _PEAK
    + """
import sys
from bayesmuscle.recording import read_tap_csv
rec = read_tap_csv(sys.argv[1], check=False)
print(rec.n_samples, peak())
"""
)
#: The reader before the hardening: the whole file as text, split into lines, parsed
#: row by row into Python lists (kept here to measure both in the same run).
_READ_OLD = (
    _PEAK
    + """
import sys
from pathlib import Path
import numpy as np
lines = Path(sys.argv[1]).read_bytes().decode("utf-8-sig").splitlines()
rows = [(i, l) for i, l in enumerate(lines, 1) if l.strip() and not l.startswith("#")][1:]
t = np.empty(len(rows)); a = np.empty(len(rows))
for k, (_, line) in enumerate(rows):
    c = line.split(",")
    t[k] = float(c[0]); a[k] = float(c[1])
print(len(rows), peak())
"""
)
_BASELINE = (
    _PEAK
    + """
import numpy, bayesmuscle.recording
print(0, peak())
"""
)


def memory() -> str:
    """Peak RSS of reading a 2,000,000-sample (49 MB) tap file, new and old reader."""
    with tempfile.TemporaryDirectory(prefix="bm-hardening-") as tmp:
        _big_file(Path(tmp))
        path = str(Path(tmp) / "big.csv")
        size_mb = Path(path).stat().st_size / 1e6
        out = {}
        for name, code in (("baseline", _BASELINE), ("new", _READ_NEW), ("old", _READ_OLD)):
            res = subprocess.run(
                [sys.executable, "-c", code, path], capture_output=True, text=True, check=True
            )
            out[name] = int(res.stdout.split()[1]) / 1024  # kB -> MB
    new, old = out["new"] - out["baseline"], out["old"] - out["baseline"]
    return (
        f"reading a {size_mb:.0f} MB tap file (2,000,000 samples; arrays 32 MB): peak RSS "
        f"above the interpreter's {out['baseline']:.0f} MB: {new:.0f} MB "
        f"({new / size_mb:.1f}x the file); the previous whole-file reader {old:.0f} MB "
        f"({old / size_mb:.1f}x)"
    )


def main() -> None:
    """Run the cases and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=None, help="run the cases whose label contains this")
    args = ap.parse_args()
    cases = [c for c in CASES if args.only is None or args.only in c.label]
    load = os.getloadavg()
    print(
        f"# {time.strftime('%Y-%m-%d %H:%M')} on {platform.node()}, {os.cpu_count()} cores, "
        f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}"
    )
    print("| input | exit | first line of the message | written or stored | ok | wall [s] |")
    print("| --- | --- | --- | --- | --- | --- |")
    n_ok = 0
    for case in cases:
        row = run_case(case)
        n_ok += row["ok"]
        msg = row["message"].replace("|", "\\|")
        print(
            f"| {row['input']} | {row['exit']} | {msg} | {row['written']} | "
            f"{'yes' if row['ok'] else 'NO'} | {row['s']:.1f} |",
            flush=True,
        )
    print(f"\n{n_ok}/{len(cases)} cases as expected")
    if args.only is None:
        numpy_s, help_s, taps_s = startup()
        print(
            f"start-up (fastest of 5, interleaved): import numpy {numpy_s * 1e3:.0f} ms; "
            f"bayesmuscle --help {help_s * 1e3:.0f} ms ({help_s / numpy_s:.1f}x); "
            f"bayesmuscle taps --help {taps_s * 1e3:.0f} ms ({taps_s / numpy_s:.1f}x); target 3x"
        )
        print(memory())


if __name__ == "__main__":
    main()
