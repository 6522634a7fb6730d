"""TrackSlots: keys -> slots in order of first use, nodes = keys where they can be."""

import pytest

from hybrid_vb.smoother import SLOT
from hybrid_vb.track_slots import TrackSlots


def test_keys_slots_and_nodes():
    ts = TrackSlots()
    assert [ts.slot(k) for k in (7, SLOT + 3, 2, 7, -1)] == [0, 1, 2, 0, 3]
    # in-range keys are their own nodes; the others take spare nodes counted down from SLOT-1
    assert ts.node == [7, SLOT - 1, 2, SLOT - 2]
    assert ts.take_pending() == [7, SLOT + 3, 2, -1]
    assert ts.take_pending() == []
    d = {0: "a", 1: "b", 2: "c", 3: "d"}  # by slot
    nodes = ts.by_node(d)
    assert list(nodes) == [2, 7, SLOT - 2, SLOT - 1]  # node order
    assert ts.by_slot(nodes) == d


def test_a_spare_node_skips_a_key_already_used_as_a_node():
    ts = TrackSlots()
    ts.slot(SLOT - 1)  # an in-range key on the first spare node
    ts.slot(-5)
    assert ts.node == [SLOT - 1, SLOT - 2]
    # a later in-range key equal to a spare node already given out gets a spare node itself
    assert ts.slot(SLOT - 2) == 2 and ts.node[2] == SLOT - 3


def test_too_many_tracks_is_a_clear_error():
    ts = TrackSlots()
    ts._spare = 1  # as if SLOT - 2 spare nodes were given out already
    ts.slot(-1)
    ts.slot(-2)
    with pytest.raises(ValueError, match="more than"):
        ts.slot(-3)
    assert -3 not in ts.slots  # the failed key left nothing behind
