"""`cia_jax.seeds`: every named stream is distinct, stable, and unmoved by new streams."""

import jax
import numpy as np
import pytest

from cia_jax import seeds


def _bits(key) -> tuple:
    return tuple(np.asarray(key).tolist())


def test_streams_and_their_indices_are_distinct():
    assert len(set(seeds.STREAMS.values())) == len(seeds.STREAMS)  # no id given twice
    keys = {(s, i): _bits(seeds.stream_key(0, s, i)) for s in seeds.STREAMS for i in range(4)}
    keys.update({(s,): _bits(seeds.stream_key(0, s)) for s in seeds.STREAMS})
    assert len(set(keys.values())) == len(keys)
    other_root = {_bits(seeds.stream_key(1, s)) for s in seeds.STREAMS}
    assert not other_root & set(keys.values())  # seed 1's streams are not seed 0's
    ints = [seeds.stream_seed(0, s) for s in seeds.STREAMS]
    assert len(set(ints)) == len(ints) and all(0 <= n < 2**31 for n in ints)


def test_a_stream_is_fold_in_of_its_fixed_id_and_does_not_move_when_a_stream_is_added(
    monkeypatch,
):
    root = jax.random.PRNGKey(7)
    want = jax.random.fold_in(jax.random.fold_in(root, seeds.STREAMS["novel_layouts"]), 3)
    assert _bits(seeds.stream_key(7, "novel_layouts", 3)) == _bits(want)
    before = {s: _bits(seeds.stream_key(7, s, 2)) for s in seeds.STREAMS}
    before_ints = {s: seeds.stream_seed(7, s) for s in seeds.STREAMS}
    grown = {"new_stream": max(seeds.STREAMS.values()) + 1, **seeds.STREAMS}
    monkeypatch.setattr(seeds, "STREAMS", grown)
    assert {s: _bits(seeds.stream_key(7, s, 2)) for s in before} == before
    assert {s: seeds.stream_seed(7, s) for s in before_ints} == before_ints
    assert _bits(seeds.stream_key(7, "new_stream", 2)) not in set(before.values())


def test_unknown_stream_is_a_one_line_error():
    with pytest.raises(KeyError) as e:
        seeds.stream_key(0, "layouts")
    assert "unknown stream 'layouts'" in str(e.value) and "novel_layouts" in str(e.value)
