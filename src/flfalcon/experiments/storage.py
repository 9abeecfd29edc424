"""Files of an experiment directory, written so that a crash never leaves a partial one.

Layout of ``DIR``::

    manifest.json                  configuration, versions, seed derivation, the status
    runs.jsonl                     one line per complete run: file, SHA-256, seeds, time
    runs/<system>/run-<k>.csv      one row per trial, written once, when the run completes
    summary.csv, summary.md        the summary table
    figures/<name>.png             one per [[figures]] entry
    discarded/<time>/...           runs that ``--force`` set aside (never deleted)

Every file is written to a temporary file in the same directory, flushed to disk (fsync) and
moved over the target with ``os.replace``, which is atomic on POSIX and Windows: a reader sees
the old file or the new one, never a mix. The CSVs format floats with ``repr``, the shortest
text that reads back to the same float, so the same numbers always give the same bytes.

The run log ``runs.jsonl`` is appended to (and flushed to disk) once per complete run, so the
cost of recording a run does not grow with the number of runs; the manifest is rewritten only
when the experiment's status changes. A resume trusts a run CSV only if its SHA-256 matches the
log (a directory without a log, from an older flfalcon, has each CSV parsed in full instead).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import re
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flfalcon.agents.base import TRIAL_FIELDS, TrialRecord
from flfalcon.experiments.config import ConfigError
from flfalcon.files import (
    LinkRefused,
    atomic_write,
    is_own_temporary,
    open_no_follow,
)

__all__ = [
    "MANIFEST",
    "RUN_LOG",
    "DamagedFile",
    "LinkRefused",
    "RunLog",
    "atomic_write",
    "csv_text",
    "read_manifest",
    "read_run",
    "read_run_log",
    "run_path",
    "stored_runs",
    "verify_run",
    "write_manifest",
]

MANIFEST = "manifest.json"
RUN_LOG = "runs.jsonl"
#: Manifest formats this version reads: 1 (per-run entries in the manifest, no run log) and 2.
MANIFEST_FORMATS = (1, 2)
MANIFEST_STATUSES = ("running", "interrupted", "failed", "complete")


class DamagedFile(ConfigError):
    """A run CSV or a manifest that this runner did not write as it is (cut, edited, garbage)."""


_INT_FIELDS = ("trial", "steps")
#: A count, or NaN where a system has none (a network's code population, say): written as an
#: integer or ``nan``, read as float so that both fit one column.
_COUNT_FIELDS = ("code_population",)
_FLOAT_FIELDS = ("episode_return", "exploitation_rate", "epsilon", "reward_vigilance")


def run_path(out: Path, label: str, run: int) -> Path:
    return Path(out) / "runs" / label / f"run-{run}.csv"


def remove_stale_temporaries(folders: Iterable[Path]) -> None:
    """Delete the temporary files a killed flfalcon left in ``folders`` (not in sub-folders).

    Only :func:`~flfalcon.files.atomic_write`'s own names are touched (they never replaced a
    real file); a user's ``.tmp-notes`` and anything in a folder flfalcon does not write stay.
    A folder that is a symbolic link is not entered.
    """
    for folder in folders:
        if folder.is_symlink() or not folder.is_dir():
            continue
        for p in folder.iterdir():
            if is_own_temporary(p.name) and p.is_file() and not p.is_symlink():
                with contextlib.suppress(OSError):
                    p.unlink()


def stored_runs(out: Path, label: str) -> Iterator[tuple[int, Path]]:
    """The ``(k, path)`` of every ``runs/<label>/run-<k>.csv`` present, in run order."""
    folder = Path(out) / "runs" / label
    if not folder.is_dir():
        return iter(())
    found = []
    for p in folder.glob("run-*.csv"):
        text = p.stem[len("run-") :]
        if text.isdigit() and text == str(int(text)):
            found.append((int(text), p))
    return iter(sorted(found))


def sha256_of(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _format_value(name: str, value: Any) -> str:
    if name == "success":  # an empty cell: the env has no known notion of success
        return "" if value is None else "1" if value else "0"
    if name in _INT_FIELDS:
        return str(int(value))
    if name in _COUNT_FIELDS:
        return "nan" if isinstance(value, float) and math.isnan(value) else str(int(value))
    if name in _FLOAT_FIELDS:
        return repr(float(value))
    return str(value)


def csv_text(records: Iterable[TrialRecord]) -> str:
    """The run CSV: a header of ``TRIAL_FIELDS``, then one row per trial, ``\\n`` line ends.

    ``success`` is written 1/0 (so a column mean is a rate), or left empty where the env has no
    known notion of success; floats use ``repr``. ``nan`` marks
    a column without meaning for the system: the baselines' reward vigilance; a deep-RL
    learner's code population, exploitation rate and reward vigilance (and epsilon for PPO).
    """
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(TRIAL_FIELDS)
    for r in records:
        writer.writerow([_format_value(name, getattr(r, name)) for name in TRIAL_FIELDS])
    return buffer.getvalue()


def read_run(path: str | Path) -> dict[str, np.ndarray]:
    """A run CSV as columns: ``success`` as bool (as float, NaN for an empty cell, if any is
    empty), trial and steps as int, outcome as str, the
    rest as float (``code_population`` too, as it may be ``nan``).

    Anything that is not such a CSV (a cut line, a garbage row, a NUL, trials out of order)
    raises :class:`DamagedFile` naming the file.
    """
    path = Path(path)
    try:
        return _read_run(path)
    except (ValueError, csv.Error, UnicodeDecodeError) as e:
        raise DamagedFile(f"{path}: damaged ({e})") from None


def _read_run(path: Path) -> dict[str, np.ndarray]:
    with path.open(newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or tuple(header) != TRIAL_FIELDS:
            raise ValueError(f"header is {header}, expected {list(TRIAL_FIELDS)}")
        rows = list(reader)
    for i, row in enumerate(rows, start=2):
        if len(row) != len(TRIAL_FIELDS):
            raise ValueError(f"line {i} has {len(row)} fields, expected {len(TRIAL_FIELDS)}")
    columns = list(zip(*rows, strict=True)) if rows else [()] * len(TRIAL_FIELDS)
    out: dict[str, np.ndarray] = {}
    for name, values in zip(TRIAL_FIELDS, columns, strict=True):
        if name == "success":
            out[name] = _success_column(values)
        elif name in _INT_FIELDS:
            out[name] = np.array(values, dtype=np.int64)
        elif name in _FLOAT_FIELDS or name in _COUNT_FIELDS:
            out[name] = np.array(values, dtype=np.float64)
        else:
            out[name] = np.array(values, dtype=str)
    if not np.array_equal(out["trial"], np.arange(1, len(rows) + 1)):
        raise ValueError("the trial column is not 1, 2, 3, ...")
    return out


def _success_column(values) -> np.ndarray:
    """The success cells as booleans; as floats (1.0, 0.0, NaN) if any is empty (unknown)."""
    if "" not in values:
        return np.array([v == "1" for v in values], dtype=bool)
    return np.array([math.nan if v == "" else float(v == "1") for v in values])


#: How :func:`verify_run` begins its answer for a run whose record is of another configuration.
STALE_RECORD = "its record in runs.jsonl is of a run made under another configuration"


def budget_problem(steps: Sequence[int], trials: int | None, timesteps: int | None) -> str | None:
    """What is wrong with a run whose trials took ``steps`` steps each, for a budget of
    ``trials`` trials or of ``timesteps`` steps (the other None); None if it is the run that
    budget makes.

    A trial budget makes exactly its trials; a step budget of ``N`` makes the trials up to the
    one in which the steps reach ``N``: at least ``N`` steps in all, fewer before the last trial.
    """
    n = len(steps)
    if timesteps is None:
        return None if n == trials else f"it holds {n} trials, expected {trials}"
    total = int(sum(steps))
    if total < timesteps:
        return f"its {n} trials take {total} steps, expected at least {timesteps}"
    if total - int(steps[-1]) >= timesteps:
        return (
            f"its first {n - 1} trials already take {total - int(steps[-1])} steps, expected "
            f"it to end with the trial that reaches {timesteps}"
        )
    return None


def verify_run(
    path: Path,
    trials: int | None,
    record: dict[str, Any] | None,
    fingerprint: str | None = None,
    timesteps: int | None = None,
) -> str | None:
    """Why the run CSV at ``path`` cannot be trusted as a complete run, or None if it can.

    With a run-log ``record`` the file's SHA-256 must match it, and, given ``fingerprint``
    (the configuration's, :meth:`Experiment.fingerprint`), so must the record's: a record of a
    run made under another configuration (a CSV copied back from ``discarded/``, whose old
    record is still in the log) vouches for nothing. Without a record (an older result
    directory) the file must parse in full and hold ``trials`` rows, or, under a step budget
    of ``timesteps`` (then ``trials`` is None), the trials that budget makes
    (:func:`budget_problem`).
    """
    try:
        if record is not None:
            if fingerprint is not None and record.get("fingerprint") != fingerprint:
                return (
                    f"{STALE_RECORD} "
                    f"(fingerprint {str(record.get('fingerprint'))[:16]!r}, this one's is "
                    f"{fingerprint!r})"
                )
            budget_differs = (
                record.get("trials") != trials
                if timesteps is None
                else record.get("timesteps") != timesteps
            )
            if sha256_of(path) != record.get("sha256") or budget_differs:
                return "its SHA-256 differs from the one recorded in runs.jsonl"
            return None
        steps = read_run(path)["steps"]
    except OSError as e:
        return e.strerror or str(e)
    except DamagedFile as e:
        return str(e).split(": damaged ", 1)[-1].strip("()")
    return budget_problem(steps.tolist(), trials, timesteps)


def count_rows(path: Path) -> int:
    """Trials in a run CSV (its lines less the header); -1 if it is unreadable or empty."""
    try:
        with path.open("rb") as f:
            first = f.readline()
            if first.rstrip(b"\r\n").decode("utf-8", "replace") != ",".join(TRIAL_FIELDS):
                return -1
            return sum(1 for _ in f)
    except OSError:
        return -1


#: How a non-finite float is stored, so the manifest is strict JSON and reads back the same.
_FLOAT_TAG = "$float"


def _json_safe(value: Any) -> Any:
    """Non-finite floats become ``{"$float": "nan"}``, so the manifest is strict JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return {_FLOAT_TAG: repr(value)}
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return value


def write_manifest(out: Path, manifest: dict[str, Any]) -> None:
    text = json.dumps(_json_safe(manifest), indent=2, sort_keys=False) + "\n"
    atomic_write(Path(out) / MANIFEST, text, inside=out)


def _decode_float(obj: dict[str, Any]) -> Any:
    if len(obj) == 1 and _FLOAT_TAG in obj and obj[_FLOAT_TAG] in ("nan", "inf", "-inf"):
        return float(obj[_FLOAT_TAG])
    return obj


def read_manifest(out: Path) -> dict[str, Any] | None:
    """The manifest of ``out``, or None when there is none.

    Raises :class:`DamagedFile` (one line) if it is not JSON or not of the manifest's shape.
    """
    path = Path(out) / MANIFEST
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"), object_hook=_decode_float)
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise DamagedFile(f"{path} is not a readable manifest: {e}") from None
    except RecursionError:
        raise DamagedFile(f"{path} is not a readable manifest: nested too deeply") from None
    problem = _manifest_problem(data)
    if problem:
        raise DamagedFile(f"{path} is not a manifest of flfalcon's: {problem}")
    return data


def _manifest_problem(data: Any) -> str | None:
    """What is wrong with the shape of a manifest, or None."""
    if not isinstance(data, dict):
        return f"expected a JSON object, got {type(data).__name__}"
    if data.get("format") not in MANIFEST_FORMATS or isinstance(data.get("format"), bool):
        return f"format is {data.get('format')!r}, expected one of {MANIFEST_FORMATS}"
    for key, kind in (("experiment", dict), ("versions", dict), ("systems", dict)):
        if not isinstance(data.get(key), kind):
            return f"{key} is {data.get(key)!r:.60}, expected a JSON object"
    if not all(isinstance(v, str) for v in data["versions"].values()):
        return "versions must map names to version strings"
    for label, system in data["systems"].items():
        if not isinstance(system, dict) or not isinstance(system.get("runs", {}), dict):
            return f"systems.{label} is {system!r:.60}, expected a JSON object"
    if data.get("status") not in MANIFEST_STATUSES:
        return f"status is {data.get('status')!r:.60}, expected one of {MANIFEST_STATUSES}"
    if not isinstance(data.get("created", ""), str):
        return f"created is {data.get('created')!r:.60}, expected a time stamp"
    return None


# -- the run log


#: The longest line of ``runs.jsonl`` read as a record (one is a few hundred bytes); a longer
#: one is not a record of this runner's, and is skipped without being held in memory.
MAX_RUN_RECORD_BYTES = 1 << 16
_BLOCK = 1 << 20
#: A record's key, found without parsing the line: ``"run": <k>`` and ``"system": "<label>"``
#: (labels need no escapes). A line this misses (keys spelt with escapes) is only skipped: its
#: run is then checked against an older record, or recomputed.
_RUN_KEY = re.compile(rb'"run"\s*:\s*(\d{1,18})\s*[,}]')
_SYSTEM_KEY = re.compile(rb'"system"\s*:\s*("(?:[^"\\]|\\.){0,400}")')


def _lines_backwards(fd: int, end: int) -> Iterator[bytes]:
    """The lines of the file ``fd`` before byte ``end``, last first, read in blocks from the end.

    Memory stays bounded: a line longer than :data:`MAX_RUN_RECORD_BYTES` is skipped.
    """
    tail = b""
    too_long = False
    while end > 0:
        start = max(0, end - _BLOCK)
        block = os.pread(fd, end - start, start) + tail
        end = start
        pieces = block.split(b"\n")
        tail = pieces[0]
        for piece in reversed(pieces[1:]):
            if too_long:  # the rest of a long line (its start is in this block)
                too_long = False
                continue
            if piece:
                yield piece
        if len(tail) > MAX_RUN_RECORD_BYTES:
            tail, too_long = b"", True
    if tail and not too_long:
        yield tail


def _record_of(line: bytes) -> dict[str, Any] | None:
    try:
        entry = json.loads(line)
    except (ValueError, RecursionError):
        return None
    if (
        isinstance(entry, dict)
        and isinstance(entry.get("system"), str)
        and isinstance(entry.get("run"), int)
        and not isinstance(entry.get("run"), bool)
        and isinstance(entry.get("sha256"), str)
    ):
        return entry
    return None


def _key_of(line: bytes) -> tuple[str, int] | None:
    run, system = _RUN_KEY.search(line), _SYSTEM_KEY.search(line)
    if run is None or system is None:
        return None
    try:
        return json.loads(system.group(1)), int(run.group(1))
    except ValueError:
        return None


def read_run_log(
    out: Path, wanted: Iterable[tuple[str, int]] | None = None
) -> dict[tuple[str, int], dict[str, Any]]:
    """The latest record of each ``(system, run)`` in ``runs.jsonl`` (unreadable lines skipped).

    A line cut short by a crash, or any line that is not a run record, is ignored: the run it
    would vouch for is then checked in full, or recomputed. With ``wanted``, only the records of
    those runs are returned, and the log is read from its end only until each is found (a
    resume needs the records of the run files present, which are the latest lines as a rule):
    the time does not grow with the records of other runs, and memory not with the log.

    A link in place of the log is refused (:class:`~flfalcon.files.LinkRefused`).
    """
    out = Path(out)
    path = out / RUN_LOG
    records: dict[tuple[str, int], dict[str, Any]] = {}
    remaining = None if wanted is None else set(wanted)
    if remaining is not None and not remaining:
        return records
    try:
        fd = open_no_follow(out, path, os.O_RDONLY)
    except FileNotFoundError:
        return records
    try:
        for line in _lines_backwards(fd, os.fstat(fd).st_size):
            if remaining is not None:
                key = _key_of(line)
                if key not in remaining:
                    continue
            entry = _record_of(line)
            if entry is None:
                continue
            key = (entry["system"], entry["run"])
            if key in records or (remaining is not None and key not in remaining):
                continue
            records[key] = entry
            if remaining is not None:
                remaining.discard(key)
                if not remaining:
                    break
    finally:
        os.close(fd)
    return records


def _complete_length(fd: int, size: int) -> int:
    """The bytes of the file ``fd`` up to its last newline, read back from the end in blocks."""
    end = size
    while end > 0:
        start = max(0, end - _BLOCK)
        newline = os.pread(fd, end - start, start).rfind(b"\n")
        if newline >= 0:
            return start + newline + 1
        end = start
    return 0


class RunLog:
    """``runs.jsonl``, opened for appending one record per complete run (each flushed to disk).

    Opening it drops a last line that a crash cut short, so the next record starts on a line of
    its own; only the end of the file is read for that. Only the holder of the output
    directory's lock may open it. A link in place of the log is refused
    (:class:`~flfalcon.files.LinkRefused`).
    """

    def __init__(self, out: Path) -> None:
        out = Path(out)
        self.path = out / RUN_LOG
        self._fd = open_no_follow(out, self.path, os.O_RDWR | os.O_CREAT | os.O_APPEND)
        try:
            size = os.fstat(self._fd).st_size
            keep = _complete_length(self._fd, size)
            if keep != size:
                os.ftruncate(self._fd, keep)
        except BaseException:
            os.close(self._fd)
            raise

    def append(self, record: dict[str, Any]) -> None:
        line = json.dumps(_json_safe(record), sort_keys=True, separators=(",", ":")) + "\n"
        try:
            os.write(self._fd, line.encode("utf-8"))
            os.fsync(self._fd)
        except OSError as error:
            raise OSError(error.errno, error.strerror or str(error), str(self.path)) from error

    def close(self) -> None:
        with contextlib.suppress(OSError):
            os.close(self._fd)

    def __enter__(self) -> RunLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
