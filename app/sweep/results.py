"""The sweep directory: `runs/<id>/` written by the driver alone (atomically), and the tables rebuilt from it.

`runs/<id>/result.json` holds the variant's status, error, overrides, varied values and summary, and the
version that made it; `trajectory.npz` is beside it with `--keep-trajectories`. `results.parquet` and
`results.csv` are always rebuilt from `runs/`, so a driver killed at any point loses no finished variant.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from app.sweep.spec import Sweep, Variant, target_rotation

RESULT = "result.json"
TARGET_COLUMNS = ("target_roll_deg", "target_pitch_deg", "target_yaw_deg")
NET_TURN_COLUMNS = ("net_turn_x_deg", "net_turn_y_deg", "net_turn_z_deg")


def runs_dir(out: Path) -> Path:
    return Path(out) / "runs"


def write_run(out: Path, record: dict[str, Any], trajectory: bytes | None = None) -> None:
    """`runs/<id>/` appears whole or not at all: built in a staging directory, then renamed into place (an
    earlier record of the same id, a failed one, is moved aside first and removed after). No fsync: a killed
    driver loses nothing the kernel holds; after a power cut an unreadable record just runs again."""
    runs = runs_dir(out)
    runs.mkdir(parents=True, exist_ok=True)
    final = runs / record["id"]
    staging = Path(tempfile.mkdtemp(prefix=f".tmp-{record['id']}-", dir=runs))
    try:
        with open(staging / RESULT, "w") as f:
            json.dump(record, f, indent=1)
            f.write("\n")
        if trajectory is not None:
            (staging / "trajectory.npz").write_bytes(trajectory)
        old = None
        if final.exists():
            old = runs / f".old-{record['id']}-{os.getpid()}"
            os.replace(final, old)
        os.replace(staging, final)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def clean_staging(out: Path) -> None:
    """Staging directories left by a driver killed while writing."""
    runs = runs_dir(out)
    if runs.is_dir():
        for p in runs.iterdir():
            if p.name.startswith((".tmp-", ".old-")):
                shutil.rmtree(p, ignore_errors=True)


def read_run(out: Path, vid: str) -> dict[str, Any] | None:
    path = runs_dir(out) / vid / RESULT
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def is_done(record: dict | None, version: str) -> bool:
    """Finished and made by this version: skipped on a new run (failed ones and other versions run again)."""
    return record is not None and record.get("status") == "ok" and record.get("version") == version


def make_record(variant: Variant, version: str, outcome: dict[str, Any]) -> dict[str, Any]:
    return {
        "id": variant.id,
        "status": outcome["status"],
        "error": outcome.get("error"),
        "version": version,
        "overrides": list(variant.overrides),
        "vary": variant.vary,
        "target_rpy_deg": target_rpy_deg(variant),
        "summary": outcome.get("summary"),
        "worker": outcome.get("worker"),
    }


def target_rpy_deg(variant: Variant) -> list[float] | None:
    """The orientation target as the scenario gives it (deg), relative to the start."""
    sc = variant.scenario
    if sc.target.base_rpy is None:
        return None
    given = (sc.data or {}).get("target", {}).get("base_rpy_deg")
    return [float(a) for a in given] if given is not None else np.degrees(sc.target.base_rpy).tolist()


def _scalar(value: Any) -> bool:
    return value is None or isinstance(value, (bool, int, float, str))


def row(record: dict[str, Any], vary_keys: tuple[str, ...]) -> dict[str, Any]:
    """One table row: id, status, error, `vary.<key>`, the target and its angle, and every scalar summary key."""
    out: dict[str, Any] = {"id": record["id"], "status": record["status"], "error": record.get("error")}
    for key in vary_keys:
        value = record.get("vary", {}).get(key)
        out[f"vary.{key}"] = value if _scalar(value) else json.dumps(value)
    rpy = record.get("target_rpy_deg")
    for name, i in zip(TARGET_COLUMNS, range(3), strict=True):
        out[name] = None if rpy is None else float(rpy[i])
    out["rotation_angle_deg"] = None if rpy is None else \
        float(np.degrees(np.arccos(np.clip((np.trace(target_rotation(rpy)) - 1.0) / 2.0, -1.0, 1.0))))
    for key, value in (record.get("summary") or {}).items():
        if key == "net_turn_deg":
            for name, v in zip(NET_TURN_COLUMNS, value, strict=True):
                out[name] = float(v)
        elif _scalar(value):
            out[key] = value
    return out


def collect_rows(out: Path, ids: list[str], vary_keys: tuple[str, ...]) -> list[dict[str, Any]]:
    """The rows of the variants in `ids` that have a record, in that order."""
    rows = []
    for vid in ids:
        record = read_run(out, vid)
        if record is not None:
            rows.append(row(record, vary_keys))
    return rows


def _column(values: list[Any]):
    """A typed column: bools, integers, floats (ints mixed in), else strings; nulls kept."""
    import pyarrow as pa

    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.array(values, pa.bool_())
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.array(values, pa.int64())
    if present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.array([None if v is None else float(v) for v in values], pa.float64())
    return pa.array([None if v is None else str(v) for v in values], pa.string())


def write_tables(out: Path, rows: list[dict[str, Any]]) -> None:
    """`results.parquet` and `results.csv`, one row per variant, columns in first-seen order, each atomically."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    columns: list[str] = []
    for r in rows:
        columns += [k for k in r if k not in columns]
    table = pa.table({c: _column([r.get(c) for r in rows]) for c in columns}) if rows else pa.table({})
    for name, write in (("results.parquet", pq.write_table), ("results.csv", pacsv.write_csv)):
        tmp = Path(out) / f".{name}.tmp"
        write(table, str(tmp))
        os.replace(tmp, Path(out) / name)


def read_table(out: Path) -> list[dict[str, Any]]:
    import pyarrow.parquet as pq

    return pq.read_table(str(Path(out) / "results.parquet")).to_pylist()


def write_sweep_json(out: Path, sweep: Sweep, version: str, git_revision: str) -> None:
    data = {
        "sweep_file": str(sweep.path),
        "sweep_text": sweep.text,
        "base_scenario": str(sweep.base),
        "orbit_teleop_version": version,
        "git_revision": git_revision,
        "vary_keys": list(sweep.vary_keys),
        "targets": sweep.has_targets,
        "ids": [v.id for v in sweep.variants],
        "overrides": {v.id: list(v.overrides) for v in sweep.variants},
    }
    tmp = Path(out) / ".sweep.json.tmp"
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(tmp, Path(out) / "sweep.json")


def read_sweep_json(out: Path) -> dict[str, Any]:
    with open(Path(out) / "sweep.json") as f:
        return json.load(f)


def finite(values) -> list[float]:
    return [float(v) for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]

