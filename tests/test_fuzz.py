"""Property tests and a fuzz run of the decoder and the log readers.

Hypothesis: frame decoding (counts independent of batching, reassembly restores what
arrived and marks the rest missing), the MCAP batch format (round trip), and arbitrary
bytes or values never raising anything but the project's own errors.

The fuzz run feeds more than 10,000 damaged inputs, made from seeded mutations of valid
ones, to the run reader, the frame decoder, the CAN log readers and the configuration
parser, under a watchdog (a hang fails the test) and with the process's peak memory
watched: zero crashes, zero hangs, and whatever a damaged run file yields is exactly a
prefix of what was written.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import resource
import signal
import time
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from corrmeas.config import parse_config
from corrmeas.decode.frames import FrameDecoder
from corrmeas.errors import ConfigError, CorrmeasError, DamagedLogError, LogFormatError
from corrmeas.protocol import dbc
from corrmeas.protocol import logformat as lf
from corrmeas.sources.files import open_recording
from tests import faults
from tests.test_pipeline import CFG_TEXT

FS = faults.FS
CHANNELS = faults.CHANNELS
_FAULTED: dict[str, faults.Faulted] = {}


def _faulted(kind: str) -> faults.Faulted:
    if kind not in _FAULTED:
        _FAULTED[kind] = faults.inject(kind)
    return _FAULTED[kind]


def _decode(frames: np.ndarray, cuts: list[int]) -> FrameDecoder:
    dec = FrameDecoder(CHANNELS, FS)
    edges = [0, *sorted(c % (frames.size + 1) for c in cuts), frames.size]
    for a, b in itertools.pairwise(edges):
        dec.push(frames[a:b])
    dec.flush()
    return dec


# ---------------------------------------------------------------------- frame decoding

FRAMES = st.binary(max_size=78 * 60).map(
    lambda b: np.frombuffer(b[: len(b) - len(b) % 78], lf.FRAME_DTYPE))


@settings(max_examples=200, deadline=None)
@given(frames=FRAMES, cuts=st.lists(st.integers(0, 60), max_size=4))
def test_decoder_takes_arbitrary_frames_without_raising(frames, cuts):
    dec = _decode(frames, cuts)
    assert dec.frames_in == frames.size
    assert 0 <= dec.frames_decoded <= frames.size
    assert all(v >= 0 for v in dec.log.summary().values())


@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from([k for k in faults.KINDS if k != "bus_silent"]),
       cuts=st.lists(st.integers(0, 5000), min_size=1, max_size=12))
def test_decoded_counts_do_not_depend_on_batching(kind, cuts):
    f = _faulted(kind)
    got = _decode(f.frames, cuts).log.summary()
    want = dict(f.counts, odometer_gap=0)  # odometer gaps are the pipeline's to find
    assert got == want


@settings(max_examples=60, deadline=None)
@given(n=st.integers(40, 160), data=st.data())
def test_reassembly_restores_what_arrived_and_marks_the_rest_missing(n, data):
    """One channel's frames with some lost and some sent twice, cut into any batches:
    every sample that arrived comes out once at its index, every lost one as NaN."""
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    raw = rng.integers(-3000, 3000, (n, 28))
    payload = dbc.encode_aba(raw * dbc.ABA_SCALE_MS2, sample_index=np.arange(n) * 28,
                             seq=np.arange(n))
    lost = data.draw(st.sets(st.integers(1, n - 2), max_size=n // 4))
    twice = data.draw(st.sets(st.integers(0, n - 1), max_size=n // 8)) - lost
    order = [k for k in range(n) if k not in lost for _ in range(2 if k in twice else 1)]
    frames = np.zeros(len(order), lf.FRAME_DTYPE)
    frames["arbitration_id"], frames["flags"], frames["length"] = dbc.ABA_IDS[0], 3, 64
    frames["data"] = payload[order]
    dec = FrameDecoder((0,), FS)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(order)), max_size=6)))
    runs = []
    for a, b in zip([0, *cuts], [*cuts, len(order)], strict=True):
        runs += dec.push(frames[a:b]).runs
    runs += dec.flush().runs
    assert next(r.first_index for r in runs) == 0
    for r0, r1 in itertools.pairwise(runs):
        assert r0.end_index == r1.first_index
    got = np.concatenate([r.samples for r in runs]).reshape(-1, 28)
    assert got.shape == (n, 28)
    keep = np.array([k not in lost for k in range(n)])
    np.testing.assert_array_equal(got[keep], raw[keep] * dbc.ABA_SCALE_MS2)
    assert np.isnan(got[~keep]).all()
    assert dec.log.counts["frames_lost"] == len(lost)
    assert dec.log.counts["duplicate"] == len(twice)
    assert sum(dec.log.summary().values()) == len(lost) + len(twice)


# -------------------------------------------------------------------- the batch format

VALID_LENGTHS = [*range(9), 12, 16, 20, 24, 32, 48, 64]


@st.composite
def frame_arrays(draw, max_frames=120):
    n = draw(st.integers(1, max_frames))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    out = np.zeros(n, lf.FRAME_DTYPE)
    ext = rng.random(n) < 0.2
    out["timestamp_ns"] = np.sort(rng.integers(0, 2**62, n))
    out["arbitration_id"] = np.where(ext, rng.integers(0, 2**29, n), rng.integers(0, 2**11, n))
    out["flags"] = rng.integers(0, 0x40, n) & ~0x08 | np.where(ext, 0x08, 0)
    out["length"] = rng.choice(VALID_LENGTHS, n)
    out["data"] = rng.integers(0, 256, (n, 64))
    out["data"][np.arange(64)[None, :] >= out["length"][:, None]] = 0
    return out


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(frames=frame_arrays(), batch=st.integers(1, 200), chunk=st.integers(1, 20_000),
       pieces=st.integers(1, 5))
def test_run_file_round_trip(tmp_path_factory, frames, batch, chunk, pieces):
    path = tmp_path_factory.mktemp("rt") / "rt.mcap"
    with lf.RunWriter(path, config_toml=CFG_TEXT, batch_frames=batch, chunk_size=chunk,
                      fsync=False) as w:
        for part in np.array_split(frames, pieces):
            w.add_batch(part)
    back = lf.load_run(path)
    assert back.damage is None
    assert back.info.config_toml == CFG_TEXT
    np.testing.assert_array_equal(back.frames, frames)


@settings(max_examples=60, deadline=None)
@given(frames=frame_arrays(max_frames=30))
def test_python_can_message_round_trip(frames):
    frames["flags"] &= ~np.uint8(0x10)  # remote frames have no data to round-trip
    frames["timestamp_ns"] //= 1000  # python-can keeps float seconds: µs survive
    frames["timestamp_ns"] *= 1000
    frames["timestamp_ns"] %= 2**51
    back = lf.frames_from_messages(lf.messages_from_frames(frames))
    np.testing.assert_array_equal(back, frames)


def _read(path: Path) -> np.ndarray:
    got: list[np.ndarray] = []
    with contextlib.suppress(LogFormatError):  # DamagedLogError is one too
        got.extend(lf.read_run(path))
    return np.concatenate(got) if got else np.zeros(0, lf.FRAME_DTYPE)


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    fr = faults.clean(0.3)
    path = tmp_path_factory.mktemp("small") / "small.mcap"
    with lf.RunWriter(path, config_toml=CFG_TEXT, batch_frames=40, chunk_size=2_000,
                      fsync=False) as w:
        w.add_batch(fr)
    return path, fr


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(blob=st.binary(max_size=4000), keep_head=st.booleans())
def test_arbitrary_bytes_as_a_run_raise_only_log_format_errors(small_run, tmp_path, blob,
                                                               keep_head):
    """Any bytes, alone or after a run's header, metadata and DBC."""
    path, _fr = small_run
    raw = path.read_bytes()
    head = raw[: raw.index(b"corrmeas.CanFrameBatch") - 64] if keep_head else b""
    bad = tmp_path / "blob.mcap"
    bad.write_bytes(head + blob)
    got = _read(bad)
    assert got.size == 0 or got.dtype == lf.FRAME_DTYPE


@settings(max_examples=80, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(payload=st.binary(max_size=78 * 4 + 10))
def test_arbitrary_batch_payload_is_read_or_reported_damaged(tmp_path, payload):
    path = tmp_path / "payload.mcap"
    path.unlink(missing_ok=True)
    w = lf.RunWriter(path, config_toml=CFG_TEXT, fsync=False)
    w._mcap.add_message(channel_id=w._channel_id, log_time=0, publish_time=0, data=payload,
                        sequence=0)
    w.close()
    bad = len(payload) % 78 or max(payload[13::78], default=0) > 64
    if bad:  # the only batch is damaged: nothing usable before it
        with pytest.raises(LogFormatError, match="before any frame batch") as info:
            list(lf.read_run(path))
        assert not isinstance(info.value, DamagedLogError)
        return
    batches = list(lf.read_run(path))
    np.testing.assert_array_equal(np.concatenate(batches).tobytes() if batches else b"",
                                  payload)


TOML_VALUES = st.one_of(
    st.integers(-(2**63), 2**63 - 1).map(str), st.floats().map(lambda x: repr(x).lower()),
    st.booleans().map(lambda b: str(b).lower()), st.text(max_size=8).map(repr),
    st.just("[]"), st.just("[1, 2]"), st.just("{}"), st.just('{ a = 1 }'),
    st.just("1979-05-27"), st.just('"seed-ballasted.toml"'), st.just('"../x.toml"'))


@settings(max_examples=200, deadline=None)
@given(line=st.sampled_from([i for i, t in enumerate(CFG_TEXT.splitlines()) if "=" in t]),
       value=TOML_VALUES)
def test_any_value_of_any_key_is_config_error_or_a_valid_config(line, value):
    lines = CFG_TEXT.splitlines()
    key = lines[line].split("=")[0].strip()
    lines[line] = f"{key} = {value}"
    error: ConfigError | None = None
    try:
        cfg = parse_config("\n".join(lines))
    except ConfigError as err:
        error = err
    if error is not None:
        assert "\n" not in str(error)
        return
    assert cfg.daq.sample_rate_hz > 0
    assert cfg.vehicle.wheel_diameter_m > 0


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(blob=st.binary(max_size=3000), suffix=st.sampled_from([".blf", ".asc", ".log"]))
def test_arbitrary_bytes_as_a_can_log_raise_only_corrmeas_errors(tmp_path, blob, suffix):
    bad = tmp_path / f"blob{suffix}"
    bad.write_bytes(blob)
    with contextlib.suppress(CorrmeasError):
        for _ in open_recording(bad).batches():
            pass


# ---------------------------------------------------------------------------- fuzz run


class _Hang(BaseException):
    """Raised by the watchdog; a BaseException, so no ``except Exception`` swallows it."""


def _mutate(rng: np.random.Generator, raw: bytes, records: list[int]) -> bytes:
    """One damaged variant of ``raw`` (the offsets of its records in ``records``)."""
    d = bytearray(raw)
    how = int(rng.integers(0, 7))
    n = len(d)
    if how == 0:  # cut short
        return bytes(d[: int(rng.integers(0, n))])
    if how == 1:  # one to eight flipped bytes
        for _ in range(int(rng.integers(1, 9))):
            d[int(rng.integers(0, n))] ^= int(rng.integers(1, 256))
        return bytes(d)
    if how == 2:  # a run of random bytes
        a = int(rng.integers(0, n))
        k = int(rng.integers(1, 64))
        d[a: a + k] = rng.integers(0, 256, min(k, n - a), np.uint8).tobytes()
        return bytes(d)
    if how == 3:  # a record's length field: huge, zero, off by a little
        at = records[int(rng.integers(0, len(records)))] + 1
        value = int(rng.choice([0, 1, 2**31, 2**32, 2**63, int(rng.integers(0, 2**16))]))
        d[at: at + 8] = value.to_bytes(8, "little")
        return bytes(d)
    if how == 4:  # a record's opcode
        d[records[int(rng.integers(0, len(records)))]] = int(rng.integers(0, 256))
        return bytes(d)
    if how == 5:  # a slice repeated, or removed
        a, b = sorted(int(x) for x in rng.integers(0, n, 2))
        return bytes(d[:b] + d[a:]) if rng.random() < 0.5 else bytes(d[:a] + d[b:])
    return bytes(d) + rng.integers(0, 256, int(rng.integers(1, 200)), np.uint8).tobytes()


def _record_offsets(path: Path) -> list[int]:
    from mcap.stream_reader import StreamReader

    out = []
    with path.open("rb") as f:
        records = iter(StreamReader(f, emit_chunks=True).records)
        while True:
            pos = f.tell()
            if next(records, None) is None:
                return out
            out.append(pos)


def _text_mutation(rng: np.random.Generator, text: str) -> str:
    lines = text.splitlines(keepends=True)
    i = int(rng.integers(0, len(lines)))
    how = int(rng.integers(0, 5))
    if how == 0:
        lines[i] = lines[i][: int(rng.integers(0, len(lines[i]) + 1))]
    elif how == 1:
        s = list(lines[i])
        for _ in range(int(rng.integers(1, 4))):
            if s:
                s[int(rng.integers(0, len(s)))] = chr(int(rng.choice([32, 35, 48, 57, 65, 70,
                                                                       120, 255, 0x263A])))
        lines[i] = "".join(s)
    elif how == 2:
        del lines[i]
    elif how == 3:
        lines.insert(i, lines[int(rng.integers(0, len(lines)))])
    else:
        lines[i] = lines[i].replace(" ", "", 1)
    return "".join(lines)


def test_fuzz_ten_thousand_damaged_inputs(tmp_path):
    """``CORRMEAS_FUZZ_SEED`` and ``CORRMEAS_FUZZ_SCALE`` (a multiple of the input counts)
    run other or more inputs, e.g. ``CORRMEAS_FUZZ_SCALE=10`` for 150,000."""
    seed = int(os.environ.get("CORRMEAS_FUZZ_SEED", "20240514"))
    scale = float(os.environ.get("CORRMEAS_FUZZ_SCALE", "1"))
    rng = np.random.default_rng(seed)
    work = Path("/dev/shm") if Path("/dev/shm").is_dir() else tmp_path
    work = Path(work) / f"corrmeas-fuzz-{rng.integers(1 << 30)}"
    work.mkdir()
    stats: dict[str, int] = {}
    crashes: list[str] = []
    slowest = 0.0

    def watchdog(_signo, _frame):
        raise _Hang

    old = signal.signal(signal.SIGALRM, watchdog)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t_start = time.monotonic()
    cpu_start = time.process_time()

    def attempt(what: str, fn, keep: Path | None = None) -> None:
        """Run one input; a crash or hang is listed (and its input file kept)."""
        nonlocal slowest
        stats[what] = stats.get(what, 0) + 1
        t0 = time.monotonic()
        signal.setitimer(signal.ITIMER_REAL, 5.0)
        failed = None
        try:
            fn()
        except CorrmeasError:
            pass
        except _Hang:
            failed = f"{what}: hang (> 5 s)"
        except Exception as err:  # any other exception is a crash
            failed = f"{what}: {type(err).__name__}: {err}"[:300]
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        if failed is not None:
            if keep is not None:
                kept = tmp_path / f"input-{len(crashes)}{keep.suffix}"
                kept.write_bytes(keep.read_bytes())
                failed += f" (input kept as {kept})"
            crashes.append(failed)
        slowest = max(slowest, time.monotonic() - t0)

    try:
        # 1. run files: 6000 mutations; what they yield must be what was written
        fr = faults.clean(0.3)
        run = work / "run.mcap"
        with lf.RunWriter(run, config_toml=CFG_TEXT, batch_frames=40, chunk_size=2_000,
                          fsync=False) as w:
            w.add_batch(fr)
        raw, recs = run.read_bytes(), _record_offsets(run)
        bad = work / "bad.mcap"

        def read_mcap():
            got = _read(bad)
            if got.size and not np.array_equal(got, fr[: got.size]):
                raise AssertionError("yielded frames that were not written")

        for _ in range(round(6000 * scale)):
            bad.write_bytes(_mutate(rng, raw, recs))
            attempt("mcap", read_mcap, bad)

        # 2. the decoder: 5000 batches, random bytes and damaged genuine frames, one
        # decoder for a while (its state carries over), then a fresh one
        genuine = faults.clean(2.0)
        dec = FrameDecoder(CHANNELS, FS)
        for i in range(round(5000 * scale)):
            if i % 300 == 0:
                dec = FrameDecoder(CHANNELS, FS)
            if rng.random() < 0.3:
                k = int(rng.integers(0, 64))
                batch = np.frombuffer(rng.integers(0, 256, 78 * k, np.uint8).tobytes(),
                                      lf.FRAME_DTYPE)
            else:
                a = int(rng.integers(0, genuine.size - 200))
                batch = genuine[a: a + int(rng.integers(1, 200))].copy()
                flat = batch.view(np.uint8).reshape(-1)
                hits = rng.integers(0, flat.size, int(rng.integers(1, 12)))
                flat[hits] = rng.integers(0, 256, hits.size)
            attempt("decoder", lambda b=batch, d=dec: (d.push(b), rng.random() < 0.05 and
                                                       d.flush()))

        # 3. CAN logs: 3000 mutations of a BLF, an ASC and a candump log
        small = faults.clean(0.15)
        for suffix in (".blf", ".asc", ".log"):
            log = work / f"run{suffix}"
            with can.Logger(str(log)) as writer:
                for m in lf.messages_from_frames(small):
                    writer.on_message_received(m)
            data = log.read_bytes()
            bad_log = work / f"bad{suffix}"

            def read_log(p=bad_log):
                for _ in open_recording(p).batches():
                    pass

            for _ in range(round(1000 * scale)):
                if suffix == ".blf" or rng.random() < 0.3:
                    bad_log.write_bytes(_mutate(rng, data, [144]))
                else:
                    bad_log.write_text(_text_mutation(rng, data.decode()))
                attempt(f"can log {suffix}", read_log, bad_log)

        # 4. configurations: 1000 mutations of the TOML
        for _ in range(round(1000 * scale)):
            text = _text_mutation(rng, CFG_TEXT)
            attempt("toml", lambda t=text: parse_config(t))
    finally:
        signal.signal(signal.SIGALRM, old)
        for p in work.iterdir():
            p.unlink()
        work.rmdir()
    elapsed = time.monotonic() - t_start
    cpu = time.process_time() - cpu_start
    grown_mib = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0) / 1024
    total = sum(stats.values())
    print(f"fuzz: {total} inputs {stats} in {elapsed:.1f} s ({cpu:.1f} s of CPU), slowest "
          f"{slowest * 1e3:.0f} ms, "
          f"peak memory +{grown_mib:.0f} MiB")
    assert total >= 10_000 * min(scale, 1.0)
    assert crashes == []
    assert grown_mib < 512
    # nothing spins: the CPU time, not the wall time a loaded machine stretches (158 s of
    # wall at load 9 against the 120 s bound)
    assert cpu < 120 * max(scale, 1.0)



@settings(max_examples=30, deadline=None)
@given(cuts=st.lists(st.integers(0, 10**6), max_size=5), data=st.data())
def test_frames_dropped_under_overload_are_not_analysed_never_lost(cuts, data):
    """Frames a live capture dropped from processing arrive marked (NOT_ANALYSED_FLAG):
    their samples are NaN and counted ``not_analysed``, nothing is ``frames_lost``, the
    odometer latches among them are used, whatever the batching."""
    frames = faults.clean(2.0)
    a = data.draw(st.integers(0, frames.size - 1))
    b = data.draw(st.integers(a + 1, frames.size))
    marked = frames.copy()
    marked["flags"][a:b] |= lf.NOT_ANALYSED_FLAG
    plain, dec = _decode(frames, []), _decode(marked, cuts)
    assert dec.frames_in == plain.frames_in == frames.size
    irr = dec.log.summary()
    is_aba = np.isin(frames["arbitration_id"][a:b], list(dbc.ABA_IDS))
    assert irr["not_analysed"] == int(is_aba.sum())
    assert irr["frames_lost"] == 0
    assert irr["odometer_gap"] == 0
    others = plain.log.summary()
    assert others.pop("not_analysed") == 0
    assert {k: v for k, v in irr.items() if k != "not_analysed"} == others
