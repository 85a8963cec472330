"""Decoder: fuzzed with corrupted streams, checked against fixtures whose damage is known."""

import json
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vitac_hw import protocol as P
from vitac_hw.codec import Decoder, decode_bytes

FIX = Path(__file__).parent / "fixtures" / "streams"


def _frames(n, seed):
    rng = np.random.default_rng(seed)
    samples = rng.integers(0, 1024, (n, 16, 16), dtype=np.uint16)
    blobs = [P.encode_frame(i, i * 3360, samples[i]) for i in range(n)]
    return samples, blobs


corruption = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 10**6), st.integers(0, 7)),
    st.tuples(st.just("drop"), st.integers(0, 10**6), st.integers(1, 40)),
    st.tuples(st.just("insert"), st.integers(0, 10**6), st.binary(min_size=1, max_size=60)),
    st.tuples(st.just("sync"), st.integers(0, 10**6), st.binary(min_size=0, max_size=8)),
)


@settings(max_examples=120, deadline=None)
@given(st.integers(0, 2**16), st.lists(corruption, max_size=6), st.lists(st.integers(3, 700), min_size=1,
                                                                           max_size=20), st.booleans())
def test_fuzzed_stream_never_raises_never_lies_and_recovers_intact_frames(seed, damage, chunks, truncate):
    n = 12
    samples, blobs = _frames(n, seed)
    starts = np.cumsum([0] + [len(b) for b in blobs])
    data = bytearray(b"".join(blobs))
    touched = []  # original-coordinate byte ranges that the damage touched
    # Apply damage from the end backwards so earlier positions keep their original meaning.
    limit = len(data)  # damage applies from the end; skip any that would overlap damage already applied
    for kind, pos, arg in sorted(((k, p % len(data), a) for k, p, a in damage), key=lambda d: -d[1]):
        end = pos + (arg if kind == "drop" else 1 if kind == "flip" else 0)
        if end > limit or (end == limit and kind != "insert" and limit < len(data)):
            continue
        limit = pos
        if kind == "flip":
            data[pos] ^= 1 << arg
            touched.append((pos, pos + 1))
        elif kind == "drop":
            del data[pos:pos + arg]
            touched.append((pos, pos + arg))
        else:
            data[pos:pos] = (P.SYNC + arg) if kind == "sync" else arg
            touched.append((pos - 1, pos + 1))
    if truncate:
        cut = len(data) - 100
        touched.append((cut, 10**9))
        data = data[:cut]
    intact = {i for i in range(n)
              if not any(lo < starts[i + 1] and hi > starts[i] for lo, hi in touched)}
    dec = Decoder()
    got = []
    pos, k = 0, 0
    while pos < len(data):
        step = chunks[k % len(chunks)]
        got += dec.feed(bytes(data[pos:pos + step]))
        pos += step
        k += 1
    got += dec.finish()
    frames = [m for m in got if isinstance(m, P.Frame)]
    for f in frames:  # zero frames accepted with a wrong payload
        assert 0 <= f.seq < n and np.array_equal(f.samples, samples[f.seq])
    assert intact <= {f.seq for f in frames}


def test_fixture_streams_match_their_damage_manifest():
    manifest = json.loads((FIX / "manifest.json").read_text())
    clean = decode_bytes((FIX / "clean.bin").read_bytes())
    reference = {int(s): a for s, a in zip(clean.batch.seq, clean.batch.samples, strict=True)}
    assert clean.counters.crc_errors == 0 and clean.counters.dropped == 0 and len(reference) == 200
    for name, entry in manifest.items():
        res = decode_bytes((FIX / f"{name}.bin").read_bytes())
        seqs = [int(s) for s in res.batch.seq]
        assert set(entry["intact_seqs"]) <= set(seqs), name
        for s, a in zip(seqs, res.batch.samples, strict=True):
            assert np.array_equal(a, reference[s]), f"{name}: frame {s} accepted with a wrong payload"
        lost = 200 - len(seqs)
        if name != "truncated_tail":
            assert res.counters.dropped == lost, name  # gaps inside the stream are counted
    assert decode_bytes((FIX / "flipped_bits.bin").read_bytes()).counters.crc_errors > 0


def test_chunking_does_not_change_the_result():
    data = (FIX / "inserted_garbage.bin").read_bytes()
    whole = decode_bytes(data)
    dec = Decoder()
    frames = []
    for i in range(0, len(data), 7):
        frames += [m for m in dec.feed(data[i:i + 7]) if isinstance(m, P.Frame)]
    frames += [m for m in dec.finish() if isinstance(m, P.Frame)]
    assert [f.seq for f in frames] == [int(s) for s in whole.batch.seq]


def test_replies_are_decoded_between_frames():
    info = P.Info((0, 1, 0), 1, 7, "padX", 16, 16, 10, P.Mode.FAST, 0, 2_000_000, False)
    data = (P.encode_message(P.MsgType.INFO, info.to_payload()) + P.reply_ack(P.MsgType.START)
            + P.encode_frame(0, 0, np.ones((16, 16))) + P.reply_error(0x55, P.ErrorCode.UNKNOWN_TYPE))
    msgs = Decoder().feed(data)
    assert [type(m).__name__ for m in msgs] == ["Info", "Ack", "Frame", "ErrorReply"]
    assert msgs[0] == info and msgs[3].code == 1


def test_board_reset_is_not_counted_as_sixty_thousand_drops():
    z = np.zeros((16, 16))
    data = b"".join(P.encode_frame(s, 0, z) for s in (100, 101, 102, 0, 1))
    res = decode_bytes(data)
    assert res.counters.dropped == 0 and res.counters.resets == 1
