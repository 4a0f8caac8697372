"""Crash-safe MCAP recording of a session, and reading it back.

One session is one MCAP file (JSON message encoding, JSON schemas). Channels:

``/session`` (``ahg.Session``)
    once, first: participant id, condition, room (name and outline), city,
    task and time limit, parameters, software version, seed when simulated.
    The same fields are also an MCAP ``Metadata`` record named ``session``.
``/ticks/user``, ``/ticks/redirection``, ``/ticks/dog``, ``/ticks/robot``,
``/ticks/command``, ``/ticks/leash`` (``ahg.ColumnBatch``)
    every tick at the loop rate (90 Hz), compactly: one message holds up to
    :data:`BATCH_ROWS` ticks as little-endian float64 columns in base64 (NaN
    where a value is absent). Together they are the per-tick record
    (:data:`COLUMNS`): user pose in P and V; ``T_VP``, injected rotation and
    its kind, distance to boundary, reset flags (the redirection); the dog in
    V and its mode; the tracked robot, ``r*``, the robot's goal and the RC
    error; the wheel command sent; the leash handle, tension and force. These
    are the inputs :class:`~controller.core.metrics.SessionMetrics` needs, so a
    report recomputes a session's figures exactly from the file. float64
    because float32 would not reproduce them bit for bit.
``/tf`` (``foxglove.FrameTransforms``) and ``/state`` (``ahg.State``)
    at :data:`VIZ_RATE_HZ` (default 30 Hz): ``T_VP`` as the transform
    ``virtual -> physical``; user, leash handle, robot, ``r*`` and robot goal
    under ``physical``; the dog under ``virtual``; ``/state`` carries plottable
    scalars. These exist so a file opens in Foxglove; analysis reads ``/ticks``.
``/events`` (``ahg.Event``)
    resets, BiPs, dog mode changes, guidance triggers, errors, as the step
    emitted them.
``/params`` (``ahg.ParamChange``)
    the parameters at start (``who = "config"``) and every change, with who
    made it (``console``, ``mqtt``, ...).
``/questionnaire`` (``ahg.Questionnaire``)
    presence and SSQ scores (see :mod:`controller.study.questionnaire`).
``/session/end`` (``ahg.SessionEnd``)
    last: completed, completion time, why it ended.

Log times are Unix nanoseconds: the wall clock at :meth:`Recorder.open` plus
the session time ``t_s`` of the record.

Crash safety. MCAP writes messages into chunks; a chunk reaches the file
only when it is closed. The recorder closes the chunk and flushes the file at
least every ``flush_period_s`` (0.5 s) of wall time, emitting the partial
tick batch first, so after ``kill -9`` everything older than about
``flush_period_s`` is on disk. :func:`read_recording` reads a complete file
with mcap's seeking reader and falls back to a streaming read that stops at
the first incomplete record of a truncated one.

Cost. The tick only builds one tuple of floats. ``threaded=True`` (the live
loop) hands it to a writer thread through a queue, so file writes, JSON and
compression never run in the loop's task; ``threaded=False`` (the simulator,
which has no deadline) does the same work inline. ``ahg bench recorder``
measures both figures the budget names (µs per tick, MB per minute).

Closing a chunk on time is mcap's public ``Writer.flush()`` (mcap >= 1.6:
"finishes the chunk in progress ... and flushes the stream"); the kill -9 test
in ``tests/io/test_recorder.py`` guards it. While it writes, the recorder holds
an exclusive ``flock`` on its file, so :func:`recover` never touches a file in use.

Crash recovery. A killed recording has no summary, so mcap's standard reader
(``make_reader(f).iter_messages()``) and Foxglove cannot index it.
:func:`recover` rewrites it into a complete, indexed MCAP (every record up to
the torn tail, plus a ``recovery`` metadata record), verifies the rewrite with
that standard reader, and only then replaces the file; the original is kept
beside it as ``FILE.crashed``. ``ahg recover FILE...`` runs it, and
``ahg run --record DIR`` / ``ahg demo --record DIR`` run it on DIR at
start-up (:func:`recover_folder`).
"""

from __future__ import annotations

import base64
import contextlib
import json
import math
import os
import queue
import struct
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any

try:
    import fcntl
except ImportError:  # not POSIX: no locking, recover() trusts the caller
    fcntl = None  # type: ignore[assignment]

import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from controller import __version__
from controller.core import record_fields
from controller.core.errors import InputError
from controller.core.step import Inputs, Outputs
from controller.io.strict_json import clean as _clean
from controller.io.strict_json import dumps as _dumps

__all__ = [
    "COLUMNS",
    "GROUPS",
    "Recorder",
    "Recording",
    "RecordingError",
    "Recovery",
    "SessionInfo",
    "append_messages",
    "find_recordings",
    "read_recording",
    "recover",
    "recover_folder",
]

MCAP_MAGIC = b"\x89MCAP0\r\n"
BATCH_ROWS = 450
"""Most ticks per ``/ticks/*`` message (5 s at 90 Hz). A live session flushes
every ``flush_period_s`` of wall time and so writes ~45-tick batches; a
simulation, which runs faster than real time, fills them."""
VIZ_RATE_HZ = 30.0
FLUSH_PERIOD_S = 0.5
CHUNK_SIZE = 512 * 1024
NAN = math.nan

DOG_MODES = record_fields.DOG_MODES
"""``dog_mode`` column codes: index in this tuple; NaN without a dog."""


class RecordingError(InputError):
    """A recording cannot be written or read. The message names the file."""


# --- the per-tick record -------------------------------------------------------------

GROUPS: dict[str, tuple[str, ...]] = record_fields.groups()
"""Columns of each ``/ticks/<group>`` channel; every batch also carries ``t_s``.
Declared once, with units and frames, in :mod:`controller.core.record_fields`."""

COLUMNS: tuple[str, ...] = record_fields.columns()
"""The per-tick row, in the order :func:`tick_row` builds it."""

EXACT: frozenset[str] = frozenset(f.name for f in record_fields.TICK_FIELDS if f.exact)
"""Columns stored as float64: what :class:`SessionMetrics` reads, so a report
reproduces the session's figures bit for bit. The others (display: poses for
replay, commands, forces; and small integer codes and flags, which float32
holds exactly) are float32: ~1e-7 relative, i.e. 0.01 mm at 100 m."""

_INDEX = {name: i for i, name in enumerate(COLUMNS)}


def _layout(group: str) -> tuple[list[int], list[int], list[str], list[str]]:
    cols = (("t_s",) if group == "user" else ()) + GROUPS[group]
    f8 = [c for c in cols if c in EXACT]
    f4 = [c for c in cols if c not in EXACT]
    return (
        [_INDEX[c] for c in f8],
        [_INDEX[c] for c in f4],
        f8 + f4,
        ["<f8"] * len(f8) + ["<f4"] * len(f4),
    )


_LAYOUT = {g: _layout(g) for g in GROUPS}
"""Per group: row indices of its float64 and float32 columns, and the message's
``columns`` and ``dtypes`` lists (float64 columns first). ``t_s`` is in ``user`` only."""


def _shuffled(block: np.ndarray) -> bytes:
    """(k, n) array -> bytes: per column, byte 0 of every value, then byte 1, ...
    (the byte shuffle of HDF5/Blosc: the slowly varying high bytes of neighbouring
    values end up next to each other, which compresses about 25 % better)."""
    k, n = block.shape
    return block.view(np.uint8).reshape(k, n, block.itemsize).transpose(0, 2, 1).tobytes()


tick_row: Callable[[Inputs, Outputs, float], tuple[float, ...]] = record_fields.row_builder()
"""One tick as the flat tuple of :data:`COLUMNS` (hot path: compiled from the declaration)."""


# --- schemas ---------------------------------------------------------------------------


def _obj(title: str, props: Mapping[str, Any], description: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {"title": title, "type": "object", "properties": dict(props)}
    if description:
        out["description"] = description
    return out


_NUM = {"type": "number"}
_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
_VEC3 = _obj("foxglove.Vector3", {"x": _NUM, "y": _NUM, "z": _NUM})
_QUAT = _obj("foxglove.Quaternion", {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
_FRAME_TRANSFORM = _obj(
    "foxglove.FrameTransform",
    {
        "timestamp": _TIME,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": _VEC3,
        "rotation": _QUAT,
    },
    "A transform between two reference frames in 3D space",
)
_ANY_OBJECT = {"type": "object", "additionalProperties": True}
_NULLABLE_NUM = {"type": ["number", "null"]}

SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.FrameTransforms": _obj(
        "foxglove.FrameTransforms",
        {"transforms": {"type": "array", "items": _FRAME_TRANSFORM}},
        "An array of FrameTransform messages",
    ),
    "ahg.ColumnBatch": _obj(
        "ahg.ColumnBatch",
        {
            "t0_s": _NUM,
            "n": {"type": "integer", "minimum": 0},
            "columns": {"type": "array", "items": {"type": "string"}},
            "dtypes": {"type": "array", "items": {"type": "string", "enum": ["<f8", "<f4"]}},
            "shuffle": {"type": "boolean"},
            "data": {
                "type": "string",
                "contentEncoding": "base64",
                "description": "each column in turn: n values of its dtype, little-endian; "
                "with shuffle, byte 0 of every value, then byte 1, ...; "
                "NaN = absent",
            },
        },
        "Consecutive ticks of some per-tick columns",
    ),
    "ahg.State": _obj(
        "ahg.State",
        {
            "timestamp": _TIME,
            "t_s": _NUM,
            "distance_to_boundary_m": _NULLABLE_NUM,
            "injected_deg_s": _NULLABLE_NUM,
            "resetting": {"type": "boolean"},
            "dog_mode": {"type": ["string", "null"]},
            "guidance_active": {"type": "boolean"},
            "rc_error_m": _NULLABLE_NUM,
            "leash_tension_n": _NULLABLE_NUM,
            "drive_left_mps": _NULLABLE_NUM,
            "drive_right_mps": _NULLABLE_NUM,
        },
        "Plottable per-tick scalars, sampled for Foxglove",
    ),
    "ahg.Event": _obj("ahg.Event", {"kind": {"type": "string"}, "t_s": _NUM, "data": _ANY_OBJECT}),
    "ahg.ParamChange": _obj(
        "ahg.ParamChange",
        {"t_s": _NUM, "who": {"type": "string"}, "changes": _ANY_OBJECT, "params": _ANY_OBJECT},
    ),
    "ahg.Session": _obj(
        "ahg.Session",
        {
            "participant_id": {"type": "string"},
            "condition": {"type": "string"},
            "room": {"type": "string"},
            "city": {"type": "string"},
            "task": {"type": "string"},
            "time_limit_s": _NULLABLE_NUM,
            "seed": {"type": ["integer", "null"]},
            "source": {"type": "string"},
            "software_version": {"type": "string"},
            "started_unix_ns": {"type": "integer"},
            "t0_s": _NUM,
            "params": _ANY_OBJECT,
            "room_outline": _ANY_OBJECT,
            "columns": {"type": "array"},
            "extra": _ANY_OBJECT,
        },
    ),
    "ahg.Questionnaire": _obj(
        "ahg.Questionnaire",
        {
            "participant_id": {"type": "string"},
            "kind": {"type": "string"},
            "items": {"type": "array", "items": {"type": "integer"}},
            "scores": _ANY_OBJECT,
            "who": {"type": "string"},
        },
    ),
    "ahg.SessionEnd": _obj(
        "ahg.SessionEnd",
        {
            "t_s": _NUM,
            "completed": {"type": "boolean"},
            "completion_time_s": _NULLABLE_NUM,
            "reason": {"type": "string"},
            "ticks": {"type": "integer"},
        },
    ),
}

TOPICS: dict[str, str] = {
    "/session": "ahg.Session",
    **{f"/ticks/{g}": "ahg.ColumnBatch" for g in GROUPS},
    "/tf": "foxglove.FrameTransforms",
    "/state": "ahg.State",
    "/events": "ahg.Event",
    "/params": "ahg.ParamChange",
    "/questionnaire": "ahg.Questionnaire",
    "/session/end": "ahg.SessionEnd",
}


# --- metadata --------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SessionInfo:
    """What a recording says about its session (the ``/session`` message).

    ``seed`` only for simulated sessions (``source = "sim"``); ``room_outline``
    is ``{"boundary": [[x, y], ...], "obstacles": [[[x, y], ...], ...]}`` in P so
    a report can draw paths without the room file; ``time_limit_s`` is the task's
    (the paper's 330 s); ``t0_s`` the session time (``Outputs.t_s``) at which the
    session started: 0 in a simulation, the loop's monotonic clock when live.
    """

    participant_id: str
    condition: str
    room: str
    city: str
    params: Mapping[str, Any]
    task: str = "navigate"
    time_limit_s: float | None = None
    seed: int | None = None
    source: str = "sim"
    room_outline: Mapping[str, Any] = field(default_factory=dict)
    extra: Mapping[str, Any] = field(default_factory=dict)
    t0_s: float = 0.0
    software_version: str = __version__

    def as_dict(self, started_unix_ns: int) -> dict[str, Any]:
        return {
            "participant_id": self.participant_id,
            "condition": self.condition,
            "room": self.room,
            "city": self.city,
            "task": self.task,
            "time_limit_s": self.time_limit_s,
            "seed": self.seed,
            "source": self.source,
            "software_version": self.software_version,
            "started_unix_ns": started_unix_ns,
            "params": dict(self.params),
            "room_outline": dict(self.room_outline),
            "columns": list(COLUMNS),
            "extra": dict(self.extra),
            "t0_s": self.t0_s,
        }


# --- writing ---------------------------------------------------------------------------

_STOP = object()


class Recorder:
    """Writes one session to an MCAP file. Use as a context manager.

    Call :meth:`tick` once per tick with the step's inputs and outputs,
    :meth:`param_change` when parameters change, :meth:`questionnaire` for
    scores entered while the file is open, :meth:`close` (or leave the
    ``with`` block) with the outcome. ``threaded=True`` moves all encoding and
    file I/O to a writer thread (use it from the live loop); errors of that
    thread surface as :class:`RecordingError` on the next call.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        info: SessionInfo,
        *,
        threaded: bool = True,
        viz_rate_hz: float = VIZ_RATE_HZ,
        flush_period_s: float = FLUSH_PERIOD_S,
        batch_rows: int = BATCH_ROWS,
        compression: str = "zstd",
    ) -> None:
        self.path = Path(path)
        self.info = info
        self.threaded = threaded
        self._viz_period_s = 1.0 / viz_rate_hz if viz_rate_hz > 0 else math.inf
        self._flush_period_s = flush_period_s
        self._batch_rows = batch_rows
        self._compression = {
            "zstd": CompressionType.ZSTD,
            "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE,
        }[compression]
        self._stream: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}
        self._rows: list[tuple[float, ...]] = []  # one batch (a tuple append: 0.7 µs/tick
        # less than extending an array("d"); numpy converts the batch at once)
        self._n = 0
        self._ticks = 0
        self._last_t_s = 0.0
        self._next_viz_t = -math.inf
        self._last_flush = 0.0
        self._start_ns = 0
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._closed = False
        self._finish_in_thread = False

    # -- lifecycle --
    def open(self) -> Recorder:
        """Create the file and write the session header (synchronously: a bad path
        fails here, not in the writer thread)."""
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._stream = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecordingError(f"{self.path}: cannot create the recording: {exc}") from exc
        _lock(self._stream)  # recover() leaves a file in use alone
        self._writer = Writer(self._stream, chunk_size=CHUNK_SIZE, compression=self._compression)
        self._writer.start(profile="", library=f"ahg {__version__}")
        schema_ids = {
            name: self._writer.register_schema(name, "jsonschema", json.dumps(schema).encode())
            for name, schema in SCHEMAS.items()
        }
        for topic, schema in TOPICS.items():
            self._channels[topic] = self._writer.register_channel(topic, "json", schema_ids[schema])
        now_ns = time.time_ns()
        t0 = self.info.t0_s
        # Log time = wall clock at open + (t_s - t0_s).
        self._start_ns = now_ns - round(t0 * 1e9)
        self._last_t_s = t0
        session = self.info.as_dict(now_ns)
        self._writer.add_metadata(
            "session",
            {k: v if isinstance(v, str) else json.dumps(_clean(v)) for k, v in session.items()},
        )
        self._write("/session", t0, session)
        self._write(
            "/params",
            t0,
            {
                "t_s": t0,
                "who": "config",
                "changes": dict(self.info.params),
                "params": dict(self.info.params),
            },
        )
        self._flush()
        if self.threaded:
            self._thread = threading.Thread(
                target=self._run, name=f"recorder {self.path.name}", daemon=True
            )
            self._thread.start()
        return self

    def __enter__(self) -> Recorder:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if not self._closed:
            self.close(reason="error" if exc_type is not None else "closed")

    def close(
        self,
        *,
        completed: bool = False,
        completion_time_s: float | None = None,
        reason: str = "stopped",
        wait: bool = True,
    ) -> None:
        """Write ``/session/end`` and the MCAP summary; stop the writer thread.

        ``wait=False`` (threaded only) returns at once and lets the writer thread
        finish the file, so a live loop does not wait for the summary to be
        written; :meth:`join` waits for it (and raises its error, if any).
        """
        if self._closed:
            return
        self._closed = True
        end = ("end", completed, completion_time_s, reason)
        if self._thread is not None:
            self._finish_in_thread = not wait
            self._queue.put(end)
            self._queue.put(_STOP)
            if not wait:
                return
            self._thread.join()
            self._thread = None
        elif self._error is None:
            self._handle(end)
        self._finish()

    def join(self, timeout_s: float | None = None) -> None:
        """Wait for a ``close(wait=False)`` to complete."""
        thread = self._thread
        if thread is not None:
            thread.join(timeout_s)
            if thread.is_alive():
                raise RecordingError(f"{self.path}: still writing after {timeout_s} s")
            self._thread = None
        if self._error is not None:
            raise RecordingError(f"{self.path}: recording failed: {self._error}") from self._error

    def _finish(self) -> None:
        try:
            if self._writer is not None and self._error is None:
                self._writer.finish()  # type: ignore[no-untyped-call]
        except Exception as exc:  # reported below with the path
            self._error = self._error or exc
        finally:
            if self._stream is not None:
                self._stream.close()
        if self._error is not None:
            raise RecordingError(f"{self.path}: recording failed: {self._error}") from self._error

    # -- the calls a session makes --
    def tick(self, inputs: Inputs, out: Outputs, dt_s: float) -> None:
        """Record one tick (the step's inputs and outputs, and its ``dt_s``)."""
        row = tick_row(inputs, out, dt_s)
        events = out.events
        if self._thread is not None:
            if self._error is not None:
                raise RecordingError(f"{self.path}: recording failed: {self._error}")
            self._queue.put((row, events))
        else:
            self._consume(row, events)
            now = time.monotonic()
            if now - self._last_flush >= self._flush_period_s:
                self._flush()

    def param_change(
        self, t_s: float, changes: Mapping[str, Any], params: Mapping[str, Any], who: str
    ) -> None:
        """Record a parameter change (``changes`` applied; ``params`` all values after)."""
        self._submit(
            (
                "msg",
                "/params",
                t_s,
                {"t_s": t_s, "who": who, "changes": dict(changes), "params": dict(params)},
            )
        )

    def event(self, t_s: float, kind: str, data: Mapping[str, Any]) -> None:
        """Record an event that did not come from the step (e.g. a session command)."""
        self._submit(("msg", "/events", t_s, {"kind": kind, "t_s": t_s, "data": dict(data)}))

    def questionnaire(self, payload: Mapping[str, Any]) -> None:
        """Record questionnaire scores (a :mod:`controller.study.questionnaire` payload)."""
        self._submit(("msg", "/questionnaire", self._last_t_s, dict(payload)))

    # -- internals --
    def _submit(self, item: Any) -> None:
        if self._thread is not None:
            self._queue.put(item)
        else:
            self._handle(item)

    def _run(self) -> None:
        get = self._queue.get
        period = self._flush_period_s
        try:
            while True:
                try:
                    item = get(timeout=period)
                except queue.Empty:
                    item = None
                if item is _STOP:
                    if self._finish_in_thread:
                        with contextlib.suppress(RecordingError):  # join() raises it
                            self._finish()
                    break
                if item is not None:
                    self._handle(item)
                if time.monotonic() - self._last_flush >= period:
                    self._flush()
        except BaseException as exc:  # surfaced on the caller's next call
            self._error = exc
            # Keep draining so the loop's queue does not grow while it learns of the error.
            while get() is not _STOP:
                pass
            if self._finish_in_thread:
                with contextlib.suppress(RecordingError):
                    self._finish()

    def _handle(self, item: Any) -> None:
        if isinstance(item, tuple) and len(item) == 2:
            self._consume(*item)
        elif item[0] == "msg":
            _, topic, t_s, payload = item
            self._write(topic, t_s, payload)
        elif item[0] == "end":
            _, completed, completion_time_s, reason = item
            self._emit_batch()
            self._write(
                "/session/end",
                self._last_t_s,
                {
                    "t_s": self._last_t_s,
                    "completed": completed,
                    "completion_time_s": completion_time_s,
                    "reason": reason,
                    "ticks": self._ticks,
                },
            )

    def _consume(self, row: tuple[float, ...], events: Sequence[Any]) -> None:
        t_s = row[0]
        self._rows.append(row)
        self._n += 1
        self._ticks += 1
        self._last_t_s = t_s
        for event in events:
            self._write(
                "/events",
                event.t_s,
                {"kind": event.kind, "t_s": event.t_s, "data": dict(event.data)},
            )
        if t_s >= self._next_viz_t:
            self._next_viz_t = t_s + self._viz_period_s - 1e-6
            self._write_viz(row)
        if self._n >= self._batch_rows:
            self._emit_batch()

    def _emit_batch(self) -> None:
        n = self._n
        if n == 0:
            return
        table = np.array(self._rows, dtype="<f8").T
        t0 = float(table[0, 0])
        for group, (i8, i4, _, _) in _LAYOUT.items():
            data = _shuffled(np.ascontiguousarray(table[i8])) + _shuffled(table[i4].astype("<f4"))
            names, dtypes = _JSON_LISTS[group]
            b64 = base64.b64encode(data).decode("ascii")
            self._writer_add(
                f"/ticks/{group}",
                t0,
                (
                    f'{{"t0_s":{t0!r},"n":{n},"columns":{names},"dtypes":{dtypes},'
                    f'"shuffle":true,"data":"{b64}"}}'
                ).encode(),
            )
        self._rows = []
        self._n = 0

    def _write_viz(self, row: tuple[float, ...]) -> None:
        """``/tf`` and ``/state`` for Foxglove, formatted directly (display precision:
        0.1 mm, 1e-5 quaternion), ~10x cheaper than building dicts for ``json``."""
        t_s = row[0]
        ns = self._start_ns + round(t_s * 1e9)
        sec = ns // 1_000_000_000
        nsec = ns % 1_000_000_000
        parts = []
        for parent, child, ix, iy, iyaw in _VIZ_FRAMES:
            x = row[ix]
            if not math.isnan(x):
                half = 0.5 * row[iyaw] if iyaw >= 0 else 0.0
                parts.append(
                    _TF % (sec, nsec, parent, child, x, row[iy], math.sin(half), math.cos(half))
                )
        self._writer_add("/tf", t_s, ('{"transforms":[' + ",".join(parts) + "]}").encode())
        dt = row[_I_DT]
        mode = row[_I_MODE]
        injected = math.degrees(row[_I_INJ]) / dt if dt > 0 else NAN
        self._writer_add(
            "/state",
            t_s,
            (
                _STATE
                % (
                    sec,
                    nsec,
                    t_s,
                    _num(row[_I_DIST]),
                    _num(injected),
                    "true" if row[_I_RESETTING] == 1.0 else "false",
                    '"distract"' if mode == 1.0 else ('"follow"' if mode == 0.0 else "null"),
                    "true" if row[_I_GUIDANCE] == 1.0 else "false",
                    _num(row[_I_RC]),
                    _num(row[_I_TENSION]),
                    _num(row[_I_LEFT]),
                    _num(row[_I_RIGHT]),
                )
            ).encode(),
        )

    def _write(self, topic: str, t_s: float, payload: Mapping[str, Any]) -> None:
        self._writer_add(topic, t_s, _dumps(payload))

    def _writer_add(self, topic: str, t_s: float, data: bytes) -> None:
        assert self._writer is not None
        ns = self._start_ns + round(t_s * 1e9)
        self._writer.add_message(self._channels[topic], ns, data, ns)

    def _flush(self) -> None:
        """Emit the partial batch, close the chunk and push it to the OS."""
        assert self._writer is not None and self._stream is not None
        self._emit_batch()
        self._writer.flush()  # type: ignore[no-untyped-call]
        self._last_flush = time.monotonic()


def _frame(parent: str, child: str, prefix: str) -> tuple[str, str, int, int, int]:
    return (
        parent,
        child,
        _INDEX[prefix + "_x_m"],
        _INDEX[prefix + "_y_m"],
        _INDEX.get(prefix + "_yaw_rad", -1),
    )


_VIZ_FRAMES = (
    _frame("virtual", "physical", "T_VP"),
    _frame("physical", "user", "user_P"),
    _frame("physical", "leash_handle", "leash"),
    _frame("physical", "robot", "robot"),
    _frame("physical", "r_star", "r_star"),
    _frame("physical", "robot_goal", "robot_goal"),
    _frame("virtual", "dog", "dog"),
)
"""``/tf`` frames: (parent, child, row index of x, y, yaw or -1). ``T_VP`` maps P to
V, so it is the pose of ``physical`` in ``virtual``."""
_TF = (
    '{"timestamp":{"sec":%d,"nsec":%d},"parent_frame_id":"%s","child_frame_id":"%s",'
    '"translation":{"x":%.4f,"y":%.4f,"z":0},"rotation":{"x":0,"y":0,"z":%.5f,"w":%.5f}}'
)
_STATE = (
    '{"timestamp":{"sec":%d,"nsec":%d},"t_s":%.4f,"distance_to_boundary_m":%s,'
    '"injected_deg_s":%s,"resetting":%s,"dog_mode":%s,"guidance_active":%s,'
    '"rc_error_m":%s,"leash_tension_n":%s,"drive_left_mps":%s,"drive_right_mps":%s}'
)
_I_DT = _INDEX["dt_s"]
_I_MODE = _INDEX["dog_mode"]
_I_INJ = _INDEX["injected_rad"]
_I_DIST = _INDEX["distance_to_boundary_m"]
_I_RESETTING = _INDEX["resetting"]
_I_GUIDANCE = _INDEX["guidance_active"]
_I_RC = _INDEX["rc_error_m"]
_I_TENSION = _INDEX["leash_tension_n"]
_I_LEFT = _INDEX["drive_left_mps"]
_I_RIGHT = _INDEX["drive_right_mps"]
_JSON_LISTS = {
    g: (json.dumps(names), json.dumps(dtypes)) for g, (_, _, names, dtypes) in _LAYOUT.items()
}


def _num(x: float) -> str:
    return f"{x:.4f}" if math.isfinite(x) else "null"


# --- reading ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Recording:
    """A recording read back.

    ``session``: the ``/session`` payload (:meth:`SessionInfo.as_dict`);
    ``ticks``: column name -> float64 array, one value per tick (:data:`COLUMNS`);
    ``events``: ``{"kind", "t_s", "data"}`` as the step emitted them, and
    ``params`` / ``questionnaires``: their payloads, in log order;
    ``end``: the ``/session/end`` payload, ``None`` if the session did not end
    cleanly; ``truncated``: the file stopped mid-record (a crash).
    """

    path: str
    session: Mapping[str, Any]
    ticks: Mapping[str, np.ndarray]
    events: tuple[Mapping[str, Any], ...]
    params: tuple[Mapping[str, Any], ...]
    questionnaires: tuple[Mapping[str, Any], ...]
    end: Mapping[str, Any] | None
    truncated: bool
    message_count: int = 0

    @property
    def n_ticks(self) -> int:
        t = self.ticks.get("t_s")
        return 0 if t is None else len(t)


_MESSAGE_OPCODE = 0x05
_MESSAGE_HEAD = struct.Struct("<HIQQ")
"""A Message record's fixed part: channel id, sequence, log time, publish time (22 bytes)."""
_RECORD_LENGTH = struct.Struct("<Q")
VIZ_TOPICS = frozenset({"/tf", "/state"})
"""The Foxglove channels: derived from the ticks for viewing, never read back."""


def _chunk_messages(
    stream: IO[bytes], summary: Any, skip: frozenset[str], out: list[tuple[str, Message]]
) -> int:
    """Append every message of the indexed chunks in file order (as ``mcap``'s
    ``iter_messages(log_time_order=False)`` yields them) except those on ``skip``
    topics, which are counted but not built; returns the count of all messages.

    mcap's reader builds a record object per message through a byte stream, which
    was a third of reading a study recording; 9 in 10 of its messages are the
    ``/tf`` and ``/state`` that a reader of the ticks skips. Raises on anything
    it does not know (the caller then reads with mcap's own stream reader)."""
    topics = {cid: channel.topic for cid, channel in summary.channels.items()}
    wanted = {cid for cid, topic in topics.items() if topic not in skip}
    count = 0
    unpack_head = _MESSAGE_HEAD.unpack_from
    unpack_length = _RECORD_LENGTH.unpack_from
    for index in summary.chunk_indexes:
        stream.seek(index.chunk_start_offset + 1 + 8)
        chunk = Chunk.read(ReadDataStream(stream))
        if chunk.compression == "zstd":
            data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
        elif chunk.compression == "":
            data = chunk.data
        else:
            raise ValueError(f"chunk compression {chunk.compression!r}")
        if len(data) != chunk.uncompressed_size:
            raise ValueError("chunk size differs from its header")
        pos = 0
        end = len(data)
        while pos < end:
            opcode = data[pos]
            (length,) = unpack_length(data, pos + 1)
            body = pos + 9
            pos = body + length
            if pos > end:
                raise ValueError("record runs past its chunk")
            if opcode != _MESSAGE_OPCODE:
                continue
            count += 1
            channel_id, sequence, log_time, publish_time = unpack_head(data, body)
            if channel_id not in topics:
                raise ValueError(f"message on unknown channel {channel_id}")
            if channel_id in wanted:
                payload = data[body + 22 : pos]
                message = Message(channel_id, log_time, payload, publish_time, sequence)
                out.append((topics[channel_id], message))
    return count


def _iter_messages(
    path: Path, stream: IO[bytes], skip: frozenset[str] = frozenset()
) -> tuple[list[tuple[str, Message]], bool, int]:
    """All (topic, message) in file order but those on ``skip`` topics, whether the
    file was truncated, and the count of all its messages (skipped ones included)."""
    out: list[tuple[str, Message]] = []
    try:
        reader = make_reader(stream)
        summary = reader.get_summary()
        if summary is not None and summary.statistics is not None:
            count = _chunk_messages(stream, summary, skip, out)
            return out, False, count
    except Exception:  # no usable summary: stream instead
        pass
    # No summary (or an unreadable one): stream from the start, stop at the first bad record.
    out = []
    count = 0
    stream.seek(0)
    channels: dict[int, str] = {}
    truncated = True
    try:
        for record in StreamReader(stream).records:
            if isinstance(record, Channel):
                channels[record.id] = record.topic
            elif isinstance(record, Message):
                topic = channels.get(record.channel_id)
                if topic is not None:
                    count += 1
                    if topic not in skip:
                        out.append((topic, record))
        truncated = False
    except Exception:  # any failure mid-stream: the tail is incomplete
        truncated = True
    return out, truncated, count


def read_recording(path: str | os.PathLike[str]) -> Recording:
    """Read a recording (complete, or cut short by a crash).

    Raises :class:`RecordingError` naming the file if it is missing, not MCAP,
    or holds no ``/session`` message.
    """
    p = Path(path)
    try:
        stream = open(p, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise RecordingError(f"{p}: cannot open: {exc.strerror or exc}") from exc
    with stream:
        magic = stream.read(len(MCAP_MAGIC))
        if magic != MCAP_MAGIC:
            raise RecordingError(f"{p}: not an MCAP recording (bad magic bytes)")
        stream.seek(0)
        messages, truncated, message_count = _iter_messages(p, stream, VIZ_TOPICS)
    session: Mapping[str, Any] | None = None
    batches: dict[str, list[dict[str, np.ndarray]]] = {g: [] for g in GROUPS}
    events: list[Mapping[str, Any]] = []
    params: list[Mapping[str, Any]] = []
    questionnaires: list[Mapping[str, Any]] = []
    end: Mapping[str, Any] | None = None
    for topic, message in messages:
        if topic.startswith("/ticks/"):
            group = topic[len("/ticks/") :]
            if group in batches:
                batches[group].append(_decode_batch(p, topic, message))
        else:
            payload = json.loads(message.data)
            if topic == "/events":
                events.append(
                    {
                        "kind": payload["kind"],
                        "t_s": payload["t_s"],
                        "data": payload.get("data") or {},
                    }
                )
            elif topic == "/session":
                session = payload
            elif topic == "/params":
                params.append(payload)
            elif topic == "/questionnaire":
                questionnaires.append(payload)
            elif topic == "/session/end":
                end = payload
    if session is None:
        raise RecordingError(
            f"{p}: not an ahg session recording (no /session message)"
            + (" - the file is truncated" if truncated else "")
        )
    ticks = _assemble(batches)
    return Recording(
        str(p),
        session,
        ticks,
        tuple(events),
        tuple(params),
        tuple(questionnaires),
        end,
        truncated,
        message_count,
    )


def _decode_batch(path: Path, topic: str, message: Message) -> dict[str, np.ndarray]:
    try:
        payload = json.loads(message.data)
        n = int(payload["n"])
        data = base64.b64decode(payload["data"])
        names = payload["columns"]
        dtypes = payload["dtypes"]
        shuffle = bool(payload.get("shuffle", False))
        columns: dict[str, np.ndarray] = {}
        offset = 0
        start = 0
        while start < len(names):  # runs of one dtype decode in one go
            dtype = dtypes[start]
            stop = start
            while stop < len(names) and dtypes[stop] == dtype:
                stop += 1
            k = stop - start
            size = np.dtype(dtype).itemsize
            raw = np.frombuffer(data, dtype=np.uint8, count=k * n * size, offset=offset)
            if shuffle:
                raw = raw.reshape(k, size, n).transpose(0, 2, 1)
            values = np.ascontiguousarray(raw).view(dtype).reshape(k, n).astype(np.float64)
            for j in range(k):
                columns[names[start + j]] = values[j]
            offset += k * n * size
            start = stop
        if offset != len(data):
            raise ValueError(f"{len(data) - offset} bytes left over")
    except (KeyError, TypeError, ValueError) as exc:
        raise RecordingError(
            f"{path}: malformed {topic} message at log time {message.log_time} ns: {exc}"
        ) from exc
    return columns


def _assemble(batches: Mapping[str, list[dict[str, np.ndarray]]]) -> dict[str, np.ndarray]:
    """Join the groups' batches into one column table, cut to the rows all groups have
    (a crash can cut a flush between two groups' messages)."""
    ticks: dict[str, np.ndarray] = {}
    lengths = []
    for group, parts in batches.items():
        names = (("t_s",) if group == "user" else ()) + GROUPS[group]
        for name in names:
            ticks[name] = (
                np.concatenate([b[name] for b in parts]) if parts else np.empty(0, dtype=np.float64)
            )
        lengths.append(len(ticks[names[0]]))
    n = min(lengths)
    return {name: ticks[name][:n] for name in COLUMNS}


def iter_rows(recording: Recording, names: Sequence[str]) -> Iterator[tuple[float, ...]]:
    """Rows of the named columns as Python floats (fast: via ``tolist``)."""
    return zip(*(recording.ticks[n].tolist() for n in names), strict=True)


@dataclass
class _Records:
    """Every record of a recording read in file order, up to a torn tail."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    messages: list[Message] = field(default_factory=list)
    torn: bool = False


def _read_records(path: Path, stream: IO[bytes]) -> _Records:
    if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
        raise RecordingError(f"{path}: not an MCAP recording (bad magic bytes)")
    stream.seek(0)
    found = _Records()
    try:
        for record in StreamReader(stream).records:
            if isinstance(record, Schema):
                found.schemas[record.id] = record
            elif isinstance(record, Channel):
                found.channels[record.id] = record
            elif isinstance(record, Metadata):
                found.metadata.append(record)
            elif isinstance(record, Message):
                found.messages.append(record)
    except Exception:  # a truncated tail: keep what was read
        found.torn = True
    return found


def _write_records(
    out: IO[bytes],
    found: _Records,
    extra: Sequence[tuple[int, bytes]] = (),
    metadata: Sequence[tuple[str, dict[str, str]]] = (),
) -> None:
    """A complete MCAP (chunked, zstd, indexed, with summary) of ``found`` plus ``extra``
    messages ``(channel id in found, data)`` at the last log time."""
    writer = Writer(out, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
    writer.start(profile="", library=f"ahg {__version__}")
    schema_map = {
        sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in found.schemas.items()
    }
    channel_map = {
        cid: writer.register_channel(
            c.topic, c.message_encoding, schema_map.get(c.schema_id, 0), c.metadata
        )
        for cid, c in found.channels.items()
    }
    for meta in found.metadata:
        writer.add_metadata(meta.name, meta.metadata)
    for name, values in metadata:
        writer.add_metadata(name, values)
    for m in found.messages:
        if m.channel_id in channel_map:
            writer.add_message(
                channel_map[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence
            )
    last_ns = max((m.log_time for m in found.messages), default=0)
    for channel_id, data in extra:
        writer.add_message(channel_map[channel_id], last_ns, data, last_ns)
    writer.finish()  # type: ignore[no-untyped-call]
    out.flush()
    os.fsync(out.fileno())


def append_messages(
    path: str | os.PathLike[str], messages: Sequence[tuple[str, Mapping[str, Any]]]
) -> None:
    """Add messages (topic, payload) to a finished recording, atomically.

    MCAP has no append, so the file is rewritten: every record read back
    (a truncated file is repaired on the way), the new messages added after the
    last one, written to a temporary file beside it and renamed over it.
    """
    p = Path(path)
    with open(p, "rb") as stream:
        found = _read_records(p, stream)
    topics = {c.topic: c.id for c in found.channels.values()}
    for topic, _ in messages:
        if topic not in topics:
            raise RecordingError(f"{p}: has no {topic} channel")
    tmp = p.with_name(p.name + ".tmp")
    with open(tmp, "wb") as out:
        _write_records(out, found, [(topics[t], _dumps(payload)) for t, payload in messages])
    os.replace(tmp, p)


def _lock(stream: IO[bytes]) -> None:
    """Hold an exclusive advisory lock on an open recording (released when it closes)."""
    if fcntl is not None:
        with contextlib.suppress(OSError):
            fcntl.flock(stream.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)


def _in_use(stream: IO[bytes]) -> bool:
    """Whether a live :class:`Recorder` (this or another process) holds the file."""
    if fcntl is None:
        return False
    try:
        fcntl.flock(stream.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    fcntl.flock(stream.fileno(), fcntl.LOCK_UN)
    return False


def _has_summary(stream: IO[bytes]) -> bool:
    try:
        stream.seek(0)
        summary = make_reader(stream).get_summary()
    except Exception:
        return False
    return summary is not None and summary.statistics is not None


@dataclass(frozen=True, slots=True)
class Recovery:
    """What :func:`recover` did to one file.

    ``status``: ``recovered`` (rewritten; the original kept as ``aside``),
    ``complete`` (had its summary: untouched), ``in-use`` (a recorder holds it:
    untouched). ``messages``: messages in the recovered file; ``last_log_time_ns``:
    the newest of them; ``torn``: the original ended in an incomplete record.
    """

    path: Path
    status: str
    messages: int = 0
    last_log_time_ns: int | None = None
    torn: bool = False
    aside: Path | None = None

    def line(self) -> str:
        """One line for the terminal."""
        if self.status == "recovered":
            when = (
                ""
                if self.last_log_time_ns is None
                else time.strftime(
                    " up to %Y-%m-%d %H:%M:%S", time.localtime(self.last_log_time_ns / 1e9)
                )
            )
            return (
                f"{self.path}: recovered {self.messages} messages{when} into an indexed "
                f"MCAP; the original is kept as {self.aside}"
            )
        if self.status == "in-use":
            return f"{self.path}: being recorded by a running process; left alone"
        return f"{self.path}: complete (has its summary); nothing to do"


def recover(path: str | os.PathLike[str]) -> Recovery:
    """Rewrite a recording without a summary (a crash) into a valid, indexed MCAP.

    Every record up to the torn tail is rewritten to ``FILE.recovering`` (fsynced),
    which is then read with mcap's standard reader (summary, statistics and every
    message in log-time order must match); only then is the original hard-linked
    (or copied) to ``FILE.crashed`` and the rewrite renamed over ``FILE``. So the
    original is never lost: until the rewrite is verified it is untouched, and
    afterwards it is ``FILE.crashed``. Raises :class:`RecordingError` naming the
    file when it is not MCAP, holds nothing recoverable, or the rewrite fails
    its check (then the original is untouched and the rewrite removed).
    """
    p = Path(path)
    try:
        stream = open(p, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise RecordingError(f"{p}: cannot open: {exc.strerror or exc}") from exc
    with stream:
        if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise RecordingError(f"{p}: not an MCAP recording (bad magic bytes)")
        if _in_use(stream):
            return Recovery(p, "in-use")
        if _has_summary(stream):
            return Recovery(p, "complete")
        stream.seek(0)
        found = _read_records(p, stream)
    if not found.channels:
        raise RecordingError(f"{p}: nothing to recover (no channel was written before the end)")
    expected = [m for m in found.messages if m.channel_id in found.channels]
    last_ns = max((m.log_time for m in expected), default=None)
    tmp = p.with_name(p.name + ".recovering")
    note = {
        "original_bytes": str(p.stat().st_size),
        "messages": str(len(expected)),
        "torn_tail": str(found.torn).lower(),
        "recovered_unix_s": f"{time.time():.3f}",
        "library": f"ahg {__version__}",
    }
    try:
        with open(tmp, "wb") as out:
            _write_records(out, found, metadata=[("recovery", note)])
        _verify(tmp, len(expected), last_ns)
    except Exception as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, RecordingError):
            raise
        raise RecordingError(f"{p}: recovery failed, original untouched: {exc}") from exc
    aside = p.with_name(p.name + ".crashed")
    with contextlib.suppress(FileNotFoundError):
        aside.unlink()
    try:
        os.link(p, aside)
    except OSError:
        import shutil

        shutil.copy2(p, aside)
    os.replace(tmp, p)
    _fsync_dir(p.parent)
    return Recovery(p, "recovered", len(expected), last_ns, found.torn, aside)


def _verify(path: Path, messages: int, last_ns: int | None) -> None:
    """The standard reader opens ``path`` by its summary and reads every message."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            raise RecordingError(f"{path}: the rewrite has no summary")
        if summary.statistics.message_count != messages:
            raise RecordingError(
                f"{path}: the rewrite's statistics count {summary.statistics.message_count} "
                f"messages, expected {messages}"
            )
        n = 0
        newest = None
        for _schema, _channel, message in reader.iter_messages():
            n += 1
            newest = message.log_time if newest is None else max(newest, message.log_time)
        if n != messages or newest != last_ns:
            raise RecordingError(f"{path}: the rewrite reads back {n} of {messages} messages")


def _fsync_dir(directory: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def recover_folder(folder: str | os.PathLike[str]) -> list[Recovery | RecordingError]:
    """:func:`recover` every ``*.mcap`` directly in ``folder`` that needs it (none: ``[]``).

    Files that are complete or in use are left out of the result; a file that
    cannot be recovered is returned as its :class:`RecordingError`.
    """
    d = Path(folder)
    if not d.is_dir():
        return []
    results: list[Recovery | RecordingError] = []
    for p in sorted(d.glob("*.mcap")):
        try:
            result = recover(p)
        except RecordingError as exc:
            results.append(exc)
            continue
        if result.status == "recovered":
            results.append(result)
    return results


def find_recordings(paths: Sequence[str | os.PathLike[str]]) -> list[Path]:
    """Expand files and folders (recursively, ``*.mcap``) into recording paths.

    Raises :class:`RecordingError` for a missing path or a folder without recordings.
    """
    found: list[Path] = []
    for item in paths:
        p = Path(item)
        if p.is_dir():
            inside = sorted(q for q in p.rglob("*.mcap") if q.is_file())
            if not inside:
                raise RecordingError(f"{p}: no recordings (*.mcap) in this folder")
            found.extend(inside)
        elif p.is_file():
            found.append(p)
        else:
            raise RecordingError(f"{p}: no such file or folder")
    return found
