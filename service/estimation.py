"""Estimator sessions hosted in a worker process, behind the estimator protocol.

The factor graph's ``push`` costs milliseconds of CPU per frame inside GTSAM and numpy,
most of it holding the interpreter lock; at a hundred concurrent flights that is most of
an interpreter, and every frame's acknowledgement (decode, checks, write-ahead, Status)
waits for the lock behind it. An :class:`EstimatorHost` is one worker process (``spawn``
start method: the service runs Zenoh's threads, and a forked copy of a threaded process
may inherit a held lock) holding the estimator sessions of many flights; the service
process keeps only the ingest path.

:class:`RemoteEstimator` implements ``StreamingWindEstimator`` for ``SessionTable``:

* ``push(frame)`` queues the frame for the host (once per flight, whichever of the
  flight's estimators is pushed first; a sender thread writes the queue to the pipe, so
  a host that is seconds behind during a burst delays layers, not acknowledgements; the
  queue is bounded by ``max_backlog`` messages, beyond which ``push`` waits: a host that
  cannot keep up at all pushes back on ingest instead of growing without bound) and
  returns at once with the layers the host has completed so far for that estimator: a
  layer is published when the next frame of its flight arrives, at most one frame period
  (1 s) after the host completed it, and in the host's order. An
  exception raised in the host's ``push`` is raised by a later ``push`` of that estimator
  (the table's isolation then stops it for that flight, as for a local one).
* ``snapshot()`` never waits for the host (a query must not stall the worker that
  acknowledges frames): it returns the profile as of the flight's last completed layer,
  which the host sends with every frame that completes one.
* ``finish()`` is a blocking request, answered after every frame sent before it (one
  ordered pipe); ``drain()`` waits for the frames sent so far and returns their layers
  (a resume uses it to publish the replayed layers as replays).
* ``close()`` frees the flight in the host (a released or suspended flight).

The host runs the frames of all its flights in arrival order on one thread, exactly the
calls a local session would make, so layers and profiles are those of a local run
(``tests/test_service_sessions.py``). If the host process dies, every call of its flights
raises :class:`EstimatorProcessLostError`; the next flight opened starts a new process, and
the session table rebuilds each lost flight there by replaying its recording (complete:
frames are written ahead of processing), publishing only the layers it had not
published yet (``SessionTable``; ``SessionLimits.estimator_recoveries`` per flight).
"""

from __future__ import annotations

import importlib
import itertools
import multiprocessing
import os
import threading
import time
from collections import deque
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

import msgspec

from inswind import InswindError
from inswind.contract.telemetry import TelemetryFrame, encode_frame
from inswind.estimators.base import FlightProfile, LayerWind

__all__ = ["EstimatorHost", "EstimatorProcessLostError", "RemoteEstimator", "RemoteEstimatorError"]

_TIMEOUT_S = 120.0


class RemoteEstimatorError(InswindError):
    """An estimator in the host raised, or the host is gone."""


class EstimatorProcessLostError(RemoteEstimatorError):
    """The host process is gone: its flights' estimator state is lost (not their data)."""


# ----------------------------------------------------------------------------- the host
def _host_main(conn: Any, parent_pid: int, nice: int) -> None:
    """The worker process: apply requests in order until the pipe closes."""
    if nice > 0:
        os.nice(nice)

    def watch() -> None:  # a killed service must not leave its host running
        while os.getppid() == parent_pid:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()
    decoder = msgspec.json.Decoder(TelemetryFrame)
    flights: dict[int, dict[str, Any]] = {}
    failed: dict[int, set[str]] = {}
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        kind = msg[0]
        if kind == "push":
            _, fid, data = msg
            ests = flights.get(fid)
            if ests is None:
                continue
            frame = decoder.decode(data)  # validated by the service before it was sent
            out: dict[str, list[LayerWind]] = {}
            errors: dict[str, str] = {}
            for name, est in ests.items():
                if name in failed[fid]:
                    continue
                try:
                    layers = est.push(frame)
                except Exception as exc:  # noqa: BLE001 - reported to the service
                    failed[fid].add(name)
                    errors[name] = repr(exc)
                    continue
                if layers:
                    out[name] = list(layers)
            if out or errors:
                snaps = {}
                for name in out:
                    try:
                        snaps[name] = ests[name].snapshot()
                    except Exception:  # noqa: BLE001 - the previous snapshot stays
                        pass
                conn.send(("layers", fid, out, errors, snaps))
        elif kind == "open":
            _, rid, fid, spec, names, data, options = msg
            try:
                module, _, attr = spec.partition(":")
                fn = getattr(importlib.import_module(module), attr)
                made = list(fn(list(names), decoder.decode(data), options))
                flights[fid] = {e.name: e for e in made}
                failed[fid] = set()
                conn.send(("reply", rid, [e.name for e in made], None))
            except Exception as exc:  # noqa: BLE001
                conn.send(("reply", rid, None, repr(exc)))
        elif kind == "finish":
            _, rid, fid = msg
            result: dict[str, FlightProfile] = {}
            errors = {}
            for name, est in flights.get(fid, {}).items():
                if name in failed.get(fid, set()):
                    continue
                try:
                    result[name] = est.finish()
                except Exception as exc:  # noqa: BLE001
                    errors[name] = repr(exc)
                    failed[fid].add(name)
            conn.send(("reply", rid, result, errors))
        elif kind == "sync":
            conn.send(("reply", msg[1], None, None))
        elif kind == "close":
            flights.pop(msg[1], None)
            failed.pop(msg[1], None)
        elif kind == "warm":
            importlib.import_module("inswind.estimators.fgo")
            importlib.import_module("inswind.estimators.raw_ins")
            conn.send(("reply", msg[1], os.getpid(), None))
        elif kind == "stop":
            return


# ------------------------------------------------------------------ the service's side
class _Link:
    """One host process and its pipe, queue and threads.

    A :class:`EstimatorHost` replaces its link when the process dies (:meth:`EstimatorHost.
    open`); a flight keeps the link it was opened on, so every call of a flight whose
    process is gone raises :class:`EstimatorProcessLostError`, never reaches the new process.
    """

    def __init__(self, nice: int, method: str, max_backlog: int) -> None:
        ctx = multiprocessing.get_context(method)
        self.conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(  # type: ignore[attr-defined]  # stubs: BaseContext
            target=_host_main, args=(child, os.getpid(), nice), name="inswind-estimators",
            daemon=True)
        self.process.start()
        child.close()
        self.out: deque[tuple[Any, ...]] = deque()
        self.out_cv = threading.Condition()
        self.max_backlog = max_backlog
        self.max_backlog_seen = 0
        self.ids = itertools.count(1)
        self.replies: dict[int, Future[Any]] = {}
        self.flights: dict[int, _Flight] = {}
        self.state_lock = threading.Lock()
        self.dead: str | None = None
        self.reader = threading.Thread(target=self._read, name="inswind-estimators-rx",
                                       daemon=True)
        self.reader.start()
        self.sender = threading.Thread(target=self._write, name="inswind-estimators-tx",
                                       daemon=True)
        self.sender.start()

    def send(self, msg: tuple[Any, ...]) -> None:
        """Queue a message for the host (in order); wait while ``max_backlog`` are queued."""
        with self.out_cv:
            while len(self.out) >= self.max_backlog and self.dead is None:
                self.out_cv.wait(1.0)
            if self.dead is not None:
                raise EstimatorProcessLostError(f"estimator process gone: {self.dead}")
            self.out.append(msg)
            self.max_backlog_seen = max(self.max_backlog_seen, len(self.out))
            self.out_cv.notify_all()

    def _die(self, why: str) -> None:
        with self.out_cv:
            self.dead = self.dead or why
            self.out.clear()
            self.out_cv.notify_all()
        with self.state_lock:
            pending = list(self.replies.values())
        for fut in pending:
            if not fut.done():
                fut.set_exception(EstimatorProcessLostError("estimator process gone"))

    def _write(self) -> None:
        while True:
            with self.out_cv:
                while not self.out and self.dead is None:
                    self.out_cv.wait()
                if self.dead is not None:
                    return
                msg = self.out.popleft()
                self.out_cv.notify_all()
            try:
                self.conn.send(msg)
            except (OSError, ValueError) as exc:
                self._die(repr(exc))
                return
            if msg[0] == "stop":
                return

    def call(self, kind: str, *args: Any) -> Any:
        rid = next(self.ids)
        fut: Future[Any] = Future()
        with self.state_lock:
            self.replies[rid] = fut
        self.send((kind, rid, *args))
        try:
            return fut.result(timeout=_TIMEOUT_S)
        finally:
            with self.state_lock:
                self.replies.pop(rid, None)

    def _read(self) -> None:
        while True:
            try:
                msg = self.conn.recv()
            except (EOFError, OSError) as exc:
                self._die(repr(exc) or "closed")
                return
            if msg[0] == "layers":
                _, fid, out, errors, snaps = msg
                with self.state_lock:
                    flight = self.flights.get(fid)
                if flight is not None:
                    flight.deliver(out, errors, snaps)
            elif msg[0] == "reply":
                _, rid, result, error = msg
                with self.state_lock:
                    waiting = self.replies.get(rid)
                if waiting is None:
                    continue
                fut = waiting
                if isinstance(result, dict) and isinstance(error, dict):  # finish
                    fut.set_result((result, error))
                elif error is not None:
                    fut.set_exception(RemoteEstimatorError(str(error)))
                else:
                    fut.set_result(result)

    def drop(self, fid: int) -> None:
        with self.state_lock:
            self.flights.pop(fid, None)

    def close(self) -> None:
        try:
            self.send(("stop",))
        except RemoteEstimatorError:
            pass
        self.sender.join(timeout=30)
        self.process.join(timeout=30)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout=10)
        self.conn.close()


@dataclass
class _Flight:
    """The service's view of one hosted flight (thread-safe inbox of completed layers)."""

    link: _Link
    fid: int
    names: list[str]
    station_id: str = ""
    sonde_id: str = ""
    sent_t_ns: int = 0
    snapshots: dict[str, FlightProfile] = field(default_factory=dict)
    layers: dict[str, list[LayerWind]] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)
    finished: tuple[dict[str, FlightProfile], dict[str, str]] | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)

    def deliver(self, out: dict[str, list[LayerWind]], errors: dict[str, str],
                snaps: dict[str, FlightProfile]) -> None:
        with self.lock:
            for name, layers in out.items():
                self.layers.setdefault(name, []).extend(layers)
            self.errors.update(errors)
            self.snapshots.update(snaps)

    def take(self, name: str) -> list[LayerWind]:
        if self.link.dead is not None and self.finished is None:
            # all of the flight's estimators are lost at once (their undelivered layers
            # too: a rebuild re-creates them)
            raise EstimatorProcessLostError(f"estimator process gone: {self.link.dead}")
        with self.lock:
            err = self.errors.pop(name, None)
            layers = self.layers.pop(name, [])
        if err is not None:
            raise RemoteEstimatorError(f"{name} in the estimator process: {err}")
        return layers

    def send_frame(self, frame: TelemetryFrame) -> None:
        if frame.t_ns > self.sent_t_ns:
            self.sent_t_ns = frame.t_ns
            self.link.send(("push", self.fid, encode_frame(frame)))

    def finish(self) -> tuple[dict[str, FlightProfile], dict[str, str]]:
        if self.finished is None:
            self.finished = self.link.call("finish", self.fid)
            self.link.send(("close", self.fid))
            self.link.drop(self.fid)
        return self.finished


class RemoteEstimator:
    """One estimator of a hosted flight (``StreamingWindEstimator``); see the module doc."""

    def __init__(self, flight: _Flight, name: str) -> None:
        self._flight = flight
        self.name = name

    def push(self, frame: TelemetryFrame) -> list[LayerWind]:
        self._flight.send_frame(frame)
        return self._flight.take(self.name)

    def collect(self) -> list[LayerWind]:
        """The layers the host has delivered and ``push`` has not returned yet, in the
        host's order (after ``finish()``: all of them)."""
        return self._flight.take(self.name)

    def drain(self) -> list[LayerWind]:
        """Wait until the host has processed every frame sent; its layers for this one."""
        self._flight.link.call("sync")
        return self._flight.take(self.name)

    def finish(self) -> FlightProfile:
        profiles, errors = self._flight.finish()
        if self.name in errors:
            raise RemoteEstimatorError(f"{self.name} in the estimator process: "
                                       f"{errors[self.name]}")
        if self.name not in profiles:
            raise RemoteEstimatorError(f"{self.name} failed in the estimator process")
        return profiles[self.name]

    def snapshot(self) -> FlightProfile:
        fl = self._flight
        if fl.finished is not None and self.name in fl.finished[0]:
            return fl.finished[0][self.name]
        with fl.lock:
            snap = fl.snapshots.get(self.name)
        if snap is not None:
            return snap
        return FlightProfile(station_id=fl.station_id, sonde_id=fl.sonde_id,
                             estimator=self.name, finished=False, launch_t_ns=None,
                             layers=[], levels=[])

    def close(self) -> None:
        """Free the flight in the host (idempotent; any of its estimators may call it)."""
        if self._flight.finished is None:
            self._flight.finished = ({}, {})
            self._flight.link.drop(self._flight.fid)
            try:
                self._flight.link.send(("close", self._flight.fid))
            except RemoteEstimatorError:
                pass  # the host is gone: nothing to free


class EstimatorHost:
    """A worker process holding estimator sessions (one per session worker thread).

    If the process dies (a crash in native code, the kernel's OOM killer), its flights'
    calls raise :class:`EstimatorProcessLostError`, and the next :meth:`open` starts a new
    process (``restarts`` counts them); the session table rebuilds the lost flights in it
    from their recordings (``SessionTable``, ``SessionLimits.estimator_recoveries``).

    Parameters
    ----------
    nice : niceness the process adds to its own.
    method : start method, ``spawn`` or ``forkserver``.
    max_backlog : messages queued for the host before ``push`` waits (16384 frames of
        ~3 kB: ~2 min of 120 flights, ~50 MB).
    """

    def __init__(self, nice: int = 0, method: str = "spawn", max_backlog: int = 16384) -> None:
        if method not in ("spawn", "forkserver"):
            raise ValueError(f"start method {method!r}: use spawn or forkserver")
        self._args = (nice, method, max_backlog)
        self._fids = itertools.count(1)
        self._lock = threading.Lock()
        self._link = _Link(*self._args)
        self.restarts = 0

    @property
    def pid(self) -> int | None:
        """The current process's id."""
        return self._link.process.pid  # type: ignore[no-any-return]

    @property
    def alive(self) -> bool:
        """Whether the current process is known to be running."""
        return self._link.dead is None

    @property
    def max_backlog_seen(self) -> int:
        return self._link.max_backlog_seen

    def backlog(self) -> int:
        """Messages queued for the host and not yet written to its pipe."""
        return len(self._link.out)

    def _current(self) -> _Link:
        """The live link, a new process if the last one died."""
        with self._lock:
            if self._link.dead is not None:
                old = self._link
                self._link = _Link(*self._args)
                self.restarts += 1
                old.conn.close()
            return self._link

    # -- API
    def warm_up(self) -> int:
        """Import the estimators in the host now (returns its pid)."""
        return int(self._current().call("warm"))

    def open(self, factory: str, names: list[str], frame: TelemetryFrame,
             options: Any) -> list[RemoteEstimator]:
        """Build a flight's estimators in the host with ``factory(names, frame, options)``
        (``module:callable``, importable there); in a new process if the last one died."""
        link = self._current()
        fid = next(self._fids)
        made = link.call("open", fid, factory, list(names), encode_frame(frame), options)
        flight = _Flight(link, fid, list(made), frame.station_id, frame.sonde_id)
        with link.state_lock:
            link.flights[fid] = flight
        return [RemoteEstimator(flight, n) for n in made]

    def close(self) -> None:
        """Stop the process (its flights are gone; recordings resume them)."""
        self._link.close()
