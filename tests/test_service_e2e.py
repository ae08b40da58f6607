"""End to end over Zenoh with an in-process router on 127.0.0.1 (no other network)."""

from __future__ import annotations

import os
import sys
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parent))

from service_fakes import FakeEstimator, make_fake, make_frames  # noqa: E402

from inswind.contract.mcap_io import read_flight  # noqa: E402
from inswind.contract.telemetry import TelemetryFrame, encode_frame  # noqa: E402
from inswind.estimators.base import FlightProfile, LayerWind  # noqa: E402
from inswind.service import keys  # noqa: E402
from inswind.service.config import Config, MetricsSection, ServiceSection  # noqa: E402
from inswind.service.logs import ListLogger  # noqa: E402
from inswind.service.messages import (  # noqa: E402
    DIAG_DECODER,
    LAYER_DECODER,
    PROFILE_DECODER,
    STATUS_DECODER,
)
from inswind.service.receiver import GroundReceiver  # noqa: E402
from inswind.service.router import client_config, embedded_router  # noqa: E402
from inswind.service.service import WindService  # noqa: E402

pytestmark = [pytest.mark.network, pytest.mark.timeout(120)]


@pytest.fixture(scope="module")
def endpoint() -> Iterator[str]:
    with embedded_router() as ep:
        yield ep


class Consumer:
    """Collects winds, profiles and statuses; events to wait on (no sleeps)."""

    def __init__(self, session: zenoh.Session, expected_profiles: int) -> None:
        self.layers: list[tuple[str, LayerWind, bytes | None]] = []
        self.profiles: dict[tuple[str, str], FlightProfile] = {}
        self.statuses: list = []
        self.lock = threading.Lock()
        self.done = threading.Event()
        self.expected = expected_profiles

        def on_wind(s: zenoh.Sample) -> None:
            with self.lock:
                att = s.attachment.to_bytes() if s.attachment is not None else None
                self.layers.append((str(s.key_expr), LAYER_DECODER.decode(s.payload.to_bytes()),
                                    att))
                assert str(s.encoding) == "application/json;inswind.LayerWind"

        def on_profile(s: zenoh.Sample) -> None:
            p = PROFILE_DECODER.decode(s.payload.to_bytes())
            with self.lock:
                self.profiles[(p.sonde_id, p.estimator)] = p
                if len(self.profiles) >= self.expected:
                    self.done.set()

        def on_status(s: zenoh.Sample) -> None:
            with self.lock:
                self.statuses.append(STATUS_DECODER.decode(s.payload.to_bytes()))

        self.subs = [session.declare_subscriber(keys.WINDS_ALL, on_wind),
                     session.declare_subscriber(keys.PROFILE_ALL, on_profile),
                     session.declare_subscriber(keys.STATUS_ALL, on_status)]

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()


def _config(tmp: Path, instance: str, estimators: tuple[str, ...] = ("raw_ins",),
            **kw) -> Config:
    return Config(service=ServiceSection(instance=instance, recordings_dir=tmp / "rec",
                                         estimators=estimators, **kw),
                  metrics=MetricsSection(port=0))


def _replay(path_frames: list[TelemetryFrame], est) -> tuple[list[LayerWind], FlightProfile]:
    live = [lw for f in path_frames for lw in est.push(f)]
    return live, est.finish()


def test_live_layers_equal_replay_of_recording(endpoint: str, tmp_path: Path) -> None:
    frames = make_frames("STN1", "S1", 250, seed=3)
    log = ListLogger()
    with zenoh.open(client_config(endpoint)) as cs:
        consumer = Consumer(cs, expected_profiles=2)
        cfg = _config(tmp_path, "e2e", estimators=("raw_ins", "fgo"))
        with WindService(cfg, zenoh_config=client_config(endpoint), logger=log,
                         factory=lambda f: make_fake(["raw_ins", "fgo"], f)) as svc, \
                zenoh.open(client_config(endpoint)) as ps, GroundReceiver(ps) as rx:
            assert rx.wait_for_service(10)
            for f in frames:
                rx.send(f)
            assert rx.drain(30)
            assert consumer.done.wait(30)
            metrics_port = svc.metrics_port
            body = urllib.request.urlopen(f"http://127.0.0.1:{metrics_port}/metrics",
                                          timeout=5).read().decode()
        consumer.close()
    assert "inswind_frames_accepted_total 250.0" in body
    assert "inswind_processing_latency_seconds_count" in body
    seg, = (tmp_path / "rec" / "STN1" / "S1" / str(frames[0].t_ns)).glob("seg-*.mcap")
    recorded = read_flight(seg).frames
    assert recorded == frames
    for name in ("raw_ins", "fgo"):
        live_ref, prof_ref = _replay(recorded, FakeEstimator(name, recorded[0]))
        live = [lw for k, lw, _ in consumer.layers if lw.estimator == name]
        assert all(k == keys.winds_key(name, "STN1", "S1") for k, lw, _ in consumer.layers
                   if lw.estimator == name)
        assert live[:len(live_ref)] == live_ref
        assert live == list(prof_ref.layers)  # the finish() flush is published too
        assert consumer.profiles[("S1", name)] == prof_ref
    assert consumer.statuses[-1].state == "finished"
    assert [s.last_seq for s in consumer.statuses if s.state == "active"] == list(range(249))


def test_two_sondes_one_sending_garbage(endpoint: str, tmp_path: Path) -> None:
    good = make_frames("STN1", "GOOD", 120, seed=4)
    bad = make_frames("STN1", "BAD", 120, seed=5)
    os.environ["FAKE_FAIL_SONDE"], os.environ["FAKE_FAIL_SEQ"] = "BAD", "60"
    try:
        with zenoh.open(client_config(endpoint)) as cs:
            consumer = Consumer(cs, expected_profiles=1)
            with WindService(_config(tmp_path, "two"), zenoh_config=client_config(endpoint),
                             logger=ListLogger(),
                             factory=lambda f: make_fake(["raw_ins"], f)) as svc, \
                    zenoh.open(client_config(endpoint)) as ps, GroundReceiver(ps) as rx:
                assert rx.wait_for_service(10)
                kb = keys.telemetry_key("STN1", "BAD")
                n_garbage = 0
                for g, b in zip(good, bad, strict=True):
                    rx.send(g)
                    rx.send(b)
                    for junk in (b"\x00\xff" * (g.seq + 1), encode_frame(bad[0]),
                                 encode_frame(g)):  # garbage, replay, wrong key
                        rx.send_raw(kb, junk)
                        n_garbage += 1
                assert rx.drain(30)
                assert consumer.done.wait(30)
                # acks cover the good frames only: the last raw junk may still be queued in
                # the service, so wait (bounded) until it has been through the decoder
                deadline = time.monotonic() + 30.0
                while (sum(svc.metrics.rejected_by_reason().values()) < n_garbage
                       and time.monotonic() < deadline):
                    time.sleep(0.02)
                rejected = svc.metrics.rejected_by_reason()
                errors = svc.metrics.value("inswind_estimator_errors_total",
                                           {"estimator": "raw_ins"})
            consumer.close()
    finally:
        del os.environ["FAKE_FAIL_SONDE"], os.environ["FAKE_FAIL_SEQ"]
    _, ref = _replay(good, FakeEstimator("raw_ins", good[0]))
    assert consumer.profiles[("GOOD", "raw_ins")] == ref
    assert ("BAD", "raw_ins") not in consumer.profiles  # its estimator failed at seq 60
    assert errors == 1
    assert sum(rejected.values()) == n_garbage
    assert rejected["key_mismatch"] == 120
    assert rejected["undecodable"] == 120
    assert rejected["duplicate"] + rejected["out_of_order"] == 120


def test_queries_during_and_after_flight(endpoint: str, tmp_path: Path) -> None:
    frames = make_frames("STN9", "Q1", 60, seed=6)
    with WindService(_config(tmp_path, "qry"), zenoh_config=client_config(endpoint),
                     logger=ListLogger(), factory=lambda f: make_fake(["raw_ins"], f)), \
            zenoh.open(client_config(endpoint)) as ps, GroundReceiver(ps) as rx:
        assert rx.wait_for_service(10)
        for f in frames[:35]:
            rx.send(f)
        assert rx.drain(30)
        replies = list(ps.get(keys.profile_key("raw_ins", "STN9", "Q1"), timeout=10))
        mid = PROFILE_DECODER.decode(replies[0].ok.payload.to_bytes())
        assert str(replies[0].ok.encoding) == "application/json;inswind.FlightProfile"
        assert not mid.finished and len(mid.layers) == 3
        wild = list(ps.get(f"{keys.PREFIX}/profile/**", timeout=10))
        assert [str(r.ok.key_expr) for r in wild] == [keys.profile_key("raw_ins", "STN9", "Q1")]
        for f in frames[35:]:
            rx.send(f)
        assert rx.drain(30)
        final = None
        for _ in range(50):  # the finish job runs off the receive path: poll the queryable
            replies = list(ps.get(keys.profile_key("raw_ins", "STN9", "Q1"), timeout=10))
            final = PROFILE_DECODER.decode(replies[0].ok.payload.to_bytes())
            if final.finished:
                break
            threading.Event().wait(0.1)
        assert final is not None and final.finished and len(final.layers) == 6
        # the final profile is published, then the flight is marked finished and counted
        # (the same finish job): poll the diagnostics for the count
        for _ in range(50):
            diag, = ps.get(keys.diag_key("qry"), timeout=10)
            d = DIAG_DECODER.decode(diag.ok.payload.to_bytes())
            if d.sessions_finished == 1:
                break
            threading.Event().wait(0.1)
        assert d.frames_accepted == 60 and d.sessions_finished == 1
    # a restarted service answers for the finished flight from disk
    with WindService(_config(tmp_path, "qry"), zenoh_config=client_config(endpoint),
                     logger=ListLogger(), factory=lambda f: make_fake(["raw_ins"], f)), \
            zenoh.open(client_config(endpoint)) as ps:
        replies = list(ps.get(keys.profile_key("raw_ins", "STN9", "Q1"), timeout=10))
        assert PROFILE_DECODER.decode(replies[0].ok.payload.to_bytes()) == final


def test_real_raw_ins_live_equals_replay(endpoint: str, tmp_path: Path) -> None:
    pytest.importorskip("inswind.estimators.raw_ins")
    from inswind.estimators.registry import make_estimators
    from inswind.scenarios.simulate import simulate_scenario

    frames = simulate_scenario("calm_short", 2).frames
    with zenoh.open(client_config(endpoint)) as cs:
        consumer = Consumer(cs, expected_profiles=1)
        with WindService(_config(tmp_path, "real"), zenoh_config=client_config(endpoint),
                         logger=ListLogger()), \
                zenoh.open(client_config(endpoint)) as ps, GroundReceiver(ps) as rx:
            assert rx.wait_for_service(10)
            for f in frames:
                rx.send(f)
            assert rx.drain(60)
            assert consumer.done.wait(60)
        consumer.close()
    st, so = frames[0].station_id, frames[0].sonde_id
    seg, = (tmp_path / "rec" / st / so / str(frames[0].t_ns)).glob("seg-*.mcap")
    recorded = read_flight(seg).frames
    assert recorded == frames
    est, = make_estimators(["raw_ins"], recorded[0])
    live_ref, prof_ref = _replay(recorded, est)
    live = [lw for _, lw, _ in consumer.layers if lw.estimator == "raw_ins"]
    assert live[:len(live_ref)] == live_ref and live_ref
    assert consumer.profiles[(so, "raw_ins")] == prof_ref


def test_publish_command_streams_a_recorded_flight(endpoint: str, tmp_path: Path) -> None:
    from inswind.contract.mcap_io import FlightWriter
    from inswind.service.publish import PublishOptions
    from inswind.service.publish import main as publish_main

    frames = make_frames("STN7", "P1", 40, seed=12)
    path = tmp_path / "flight.mcap"
    with FlightWriter(path, metadata={"scenario": "synthetic"}, with_truth=False) as w:
        for f in frames:
            w.write_frame(f)
    out: list[str] = []
    with zenoh.open(client_config(endpoint)) as cs:
        consumer = Consumer(cs, expected_profiles=1)
        with WindService(_config(tmp_path, "pub"), zenoh_config=client_config(endpoint),
                         logger=ListLogger(), factory=lambda f: make_fake(["raw_ins"], f)):
            rc = publish_main(PublishOptions(source=str(path), rate="200x", connect=endpoint,
                                             wait_s=10, drain_s=30), print_fn=out.append)
            assert consumer.done.wait(30)
        consumer.close()
    assert rc == 0 and '"acknowledged": true' in out[-1]
    _, ref = _replay(frames, FakeEstimator("raw_ins", frames[0]))
    assert consumer.profiles[("P1", "raw_ins")] == ref
