"""The fixed synthetic benchmark: its splits and what kind of road each sequence drives."""

import pytest

from lanegraph.data.synthetic_splits import benchmark_sequences, road_kinds, split_seeds
from lanegraph.errors import InputError
from lanegraph.sim.road_layouts import LAYOUTS
from lanegraph.sim.world import SyntheticSequence


def test_splits_are_disjoint_fixed_seed_ranges():
    train, val, test = (set(split_seeds(s)) for s in ("train", "val", "test"))
    assert (len(train), len(val), len(test)) == (1000, 50, 50)
    assert not (train & val or train & test or val & test)
    assert split_seeds("test", 3) == [300000, 300001, 300002]
    with pytest.raises(InputError, match="synthetic:nope: unknown split"):
        split_seeds("nope")


def test_road_kinds_name_the_sequences_and_agree_with_the_built_world():
    kinds = road_kinds("val", 4)
    assert list(kinds) == [s.name for s in benchmark_sequences("val", 4)]
    for name, kind in kinds.items():
        assert kind["layout"] in LAYOUTS and isinstance(kind["left_hand"], bool) and isinstance(kind["rolling"], bool)
    seq = SyntheticSequence(200003)
    assert kinds[seq.name] == {"layout": seq.layout, "left_hand": seq.left_hand, "rolling": not seq.terrain.flat}
    assert road_kinds("val", 4) == kinds  # from the seeds alone: the same every time
