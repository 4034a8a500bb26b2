import numpy as np
import pytest

from lanegraph.sim.road_layouts import LAYOUTS, make_layout
from lanegraph.sim.road_network import RoadNetworkBuilder


@pytest.mark.parametrize("kind", LAYOUTS)
@pytest.mark.parametrize("left_hand", [False, True])
def test_every_successor_starts_where_its_predecessor_ends(kind, left_hand):
    for seed in range(3):
        net = make_layout(kind, np.random.default_rng(seed), left_hand)
        assert len(net.lanes) > 3
        for lane in net.lanes:
            for j in lane.successors:
                assert np.linalg.norm(net.lanes[j].centerline[0] - lane.centerline[-1]) < 0.05


def _cross_junction(left_hand=False, lanes=1):
    b = RoadNetworkBuilder(left_hand=left_hand, rng=np.random.default_rng(0), missing_marking_p=0.0)
    c = b.add_node((0.0, 0.0))
    arms = [b.add_node(p) for p in [(0.0, -100.0), (100.0, 0.0), (0.0, 100.0), (-100.0, 0.0)]]
    for a in arms:
        b.add_road(a, c, lanes, lanes)
    return b.build()


def _movements(net):
    """(entering heading, leaving heading) of every connector."""
    out = []
    for lane in net.lanes:
        if lane.in_junction:
            d0 = lane.centerline[1] - lane.centerline[0]
            d1 = lane.centerline[-1] - lane.centerline[-2]
            out.append((np.arctan2(d0[1], d0[0]), np.arctan2(d1[1], d1[0])))
    return out


def test_four_way_junction_has_a_connector_for_every_legal_turn():
    net = _cross_junction()
    moves = _movements(net)
    assert len(moves) == 12  # 4 arms × (left, straight, right), no U-turns
    turns = sorted(round(np.degrees((b - a + np.pi) % (2 * np.pi) - np.pi) / 90) for a, b in moves)
    assert turns == [-1] * 4 + [0] * 4 + [1] * 4
    assert len(net.junction_centers) == 1


def test_traffic_side_and_turn_lanes():
    for left_hand in (False, True):
        net = _cross_junction(left_hand, lanes=2)
        # The lanes arriving from the south (heading +y) lie right of the road's axis in right-hand traffic.
        north = [l for l in net.lanes if not l.in_junction and l.centerline[-1, 1] > l.centerline[0, 1] + 10
                 and l.centerline[0, 1] < -5]
        xs = [l.centerline[:, 0].mean() for l in north]
        assert all(x > 0 for x in xs) != left_hand
        # The near turn (right in RHT, left in LHT) starts from the outermost lane only.
        near_sign = -1 if not left_hand else 1
        from_south = [l for l in net.lanes if l.in_junction and l.centerline[0, 1] < -5
                      and l.centerline[1, 1] - l.centerline[0, 1] > 0.4]  # connectors entering heading north
        near = [l for l in from_south if np.sign(l.centerline[-1, 0] - l.centerline[0, 0]) == -near_sign
                and abs(l.centerline[-1, 0] - l.centerline[0, 0]) > 5]
        assert len(from_south) == 4  # two straight, one near turn, one far turn
        assert len(near) == 1
        assert abs(near[0].centerline[0, 0]) == pytest.approx(max(abs(x) for x in xs), abs=0.1)


def test_roundabout_circulates_the_right_way():
    for left_hand in (False, True):
        b = RoadNetworkBuilder(left_hand=left_hand, rng=np.random.default_rng(1))
        c = b.add_node((0.0, 0.0))
        for p in [(0.0, -150.0), (150.0, 0.0), (0.0, 150.0)]:
            b.add_road(b.add_node(p), c, 1, 1)
        b.make_roundabout(c, 15.0)
        net = b.build()
        ring = [l for l in net.lanes if l.in_junction and np.allclose(np.linalg.norm(l.centerline, axis=1), 15.0, atol=1e-6)]
        assert len(ring) == 6  # split at 3 entries and 3 exits
        for lane in ring:
            p, q = lane.centerline[0], lane.centerline[-1]
            ccw = p[0] * q[1] - p[1] * q[0] > 0
            assert ccw != left_hand
        # The ring is closed: following successors among ring lanes returns to the start.
        ids = {id(l): k for k, l in enumerate(net.lanes)}
        ring_ids = {ids[id(l)] for l in ring}
        start = ids[id(ring[0])]
        k, seen = start, 0
        while True:
            nxt = [j for j in net.lanes[k].successors if j in ring_ids]
            k = nxt[0]
            seen += 1
            if k == start or seen > 10:
                break
        assert seen == 6


def test_merge_and_split_connect_all_lanes():
    b = RoadNetworkBuilder(rng=np.random.default_rng(0))
    n = [b.add_node((0.0, 0.0)), b.add_node((100.0, 0.0)), b.add_node((200.0, 0.0))]
    b.add_road(n[0], n[1], 2, 0)
    b.add_road(n[1], n[2], 1, 0)  # two lanes merge into one
    net = b.build()
    first = [l for l in net.lanes if l.road == 0]
    second = [k for k, l in enumerate(net.lanes) if l.road == 1]
    for lane in first:
        assert lane.successors  # both lanes go on
        assert all(net.lanes[c].successors == second for c in lane.successors)


def test_many_seeds_build():
    """Layouts never fail to build (regression: corridor sections once came out too short to trim)."""
    for seed in range(60):
        rng = np.random.default_rng([seed, 7])
        make_layout(LAYOUTS[seed % 3], rng, bool(seed % 2))
