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


def test_retired_keys_beyond_the_cap_are_forgotten_oldest_first(monkeypatch):
    """More than MAX_RETIRED retired keys: the oldest are forgotten (take_forgotten reports
    them, their nodes free again) and come back afresh; the newer ones get their nodes back."""
    from hybrid_vb import track_slots

    monkeypatch.setattr(track_slots, "MAX_RETIRED", 3)
    ts = TrackSlots()
    for k in (-1, -2, -3, -4, -5):
        ts.slot(k)
    ts.take_pending()
    nodes = dict(zip(ts.key, ts.node))
    ts.retire([0, 1])  # -1, -2
    assert ts.take_forgotten() == []
    ts.retire([0, 1, 2])  # -3, -4, -5: five retired, two over the cap
    assert ts.take_forgotten() == [(-1, nodes[-1]), (-2, nodes[-2])]
    assert list(ts.retired) == [-3, -4, -5]
    assert ts.slot(-4) == 0 and ts.node[0] == nodes[-4]  # kept: its node back
    # forgotten: -1 comes back afresh, a new slot and a free node (not one of the nodes still
    # reserved for -3 and -5, nor -4's), and its old node is no longer reserved
    assert ts.slot(-1) == 1
    assert -1 not in ts.retired and ts._reserved == {nodes[-3], nodes[-5]}
    assert ts.node[1] not in {nodes[-3], nodes[-4], nodes[-5]}
    assert len(set(ts.node)) == len(ts.node) == 2
