"""Hardening of batches: confined manifests, nothing echoed, spreadsheet-safe CSV, orphans."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
import unicodedata
from pathlib import Path

import pandas as pd
import pytest

from bayesmuscle import store
from bayesmuscle._io import spreadsheet_safe, spreadsheet_safe_frame
from bayesmuscle.batch import read_batch_manifest
from bayesmuscle.cli import main
from bayesmuscle.errors import InputError
from tests.batch.helpers import HEADER
from tests.store.helpers import _scan, fake_analyze

FORMULA = "=1+cmd|' /C calc'!A0"
SECRET = "root:x:0:0:root:/root:/bin/bash"
#: A worker must notice its driver's death within this long [s] (it polls every 1 s).
ORPHAN_TIMEOUT_S = 30.0


def test_spreadsheet_safe_is_owasps_rule():
    for cell in ("=SUM(A1)", "+1", "-x", "@cmd", "\tx", "\rx"):
        assert spreadsheet_safe(cell) == "'" + cell
    assert spreadsheet_safe("S01") == "S01" and spreadsheet_safe(-0.5) == -0.5
    df = pd.DataFrame({"subject": [FORMULA, "ok"], "Pi_T": [-0.5, 1.0]})
    safe = spreadsheet_safe_frame(df)
    assert safe["subject"].tolist() == ["'" + FORMULA, "ok"]
    assert safe["Pi_T"].tolist() == [-0.5, 1.0] and df["subject"][0] == FORMULA


def test_db_export_escapes_formulas(tmp_path):
    db = tmp_path / "s.db"
    store.init_store(db)
    rel, ten = _scan(tmp_path / "scan", 3.0, 5)
    store.add_session(
        db, FORMULA, "@biceps", "2024-05-01", relaxed=rel, tensed=ten, analyze=fake_analyze
    )
    out = tmp_path / "export.csv"
    store.export_csv(db, out)
    with open(out, newline="") as fh:
        (row,) = list(csv.DictReader(fh))
    assert row["subject"] == "'" + FORMULA and row["muscle"] == "'@biceps"
    assert float(row["Pi_T_mean"]) > 0  # numbers are numbers


def _manifest(folder: Path, files: list[str], subject: str = "S01", side: str = "L") -> Path:
    lines = [HEADER] + [
        f'"{subject}",biceps,{side},2024-05-01,{"relaxed" if i % 2 == 0 else "tensed"},{f}'
        for i, f in enumerate(files)
    ]
    path = folder / "MANIFEST.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_root_confines_the_manifest(tmp_path, capsys):
    inside = tmp_path / "data"
    inside.mkdir()
    (inside / "a.csv").write_text("x\n")
    (inside / "b.csv").write_text("x\n")
    (inside / "escape.csv").symlink_to("/etc/hostname")
    manifest = _manifest(inside, ["a.csv", "b.csv", "/etc/hostname", "escape.csv"])
    with pytest.raises(InputError, match=r"2 tap file\(s\) lie outside --root.*line 4; line 5"):
        read_batch_manifest(manifest, root=inside)
    assert len(read_batch_manifest(manifest)) == 4  # without a root: anywhere
    out = tmp_path / "out"
    assert main(["batch", str(manifest), "--out", str(out), "--root", str(inside)]) == 2
    assert "outside --root" in capsys.readouterr().err and not out.exists()


def test_manifest_names_and_sides_have_one_spelling(tmp_path):
    (tmp_path / "a.csv").write_text("x\n")
    (tmp_path / "b.csv").write_text("x\n")
    nfd = unicodedata.normalize("NFD", "José")
    rows = read_batch_manifest(_manifest(tmp_path, ["a.csv", "b.csv"], subject=nfd, side="right"))
    assert {r.subject for r in rows} == {unicodedata.normalize("NFC", "José")}
    assert {r.side for r in rows} == {"R"}
    with pytest.raises(InputError, match=r"line 2.*not a side"):
        read_batch_manifest(_manifest(tmp_path, ["a.csv", "b.csv"], side="middle"))


@pytest.mark.slow
def test_batch_table_is_safe_and_echoes_no_file_content(tmp_path):
    for name in ("a.csv", "b.csv"):
        (tmp_path / name).write_text(SECRET + "\n")
    manifest = _manifest(tmp_path, ["a.csv", "b.csv"], subject=FORMULA)
    out = tmp_path / "out"
    assert (
        main(["batch", str(manifest), "--out", str(out), "--workers", "1", "--no-progress"]) == 1
    )
    text = (out / "results.csv").read_text()
    assert "root:x" not in text and "/bin/bash" not in text
    df = pd.read_csv(out / "results.csv")
    assert df["subject"].tolist() == ["'" + FORMULA]
    if (out / "results.parquet").exists():  # Parquet keeps the text as it is
        assert pd.read_parquet(out / "results.parquet")["subject"].tolist() == [FORMULA]


_DRIVER = """
import os, sys, time
from bayesmuscle._parallel import local_pool
from bayesmuscle.batch.executors import _init_worker
if __name__ == "__main__":
    with local_pool(1, "spawn", _init_worker) as pool:
        print(pool.submit(os.getpid).result(), flush=True)
        pool.submit(time.sleep, 600)
        time.sleep(600)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as fh:  # a zombie is gone too
        return fh.read().split(") ")[-1].split()[0] != "Z"


@pytest.mark.slow
def test_workers_exit_when_the_driver_is_killed(tmp_path):
    script = tmp_path / "driver.py"
    script.write_text(_DRIVER)
    driver = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        worker = int(driver.stdout.readline())
        assert _alive(worker)
        driver.send_signal(signal.SIGKILL)
        driver.wait(10)
        deadline = time.monotonic() + ORPHAN_TIMEOUT_S
        while _alive(worker) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not _alive(worker), "the worker outlived its driver"
    finally:
        driver.kill()
