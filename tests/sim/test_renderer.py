import numpy as np

from lanegraph.sim.renderer import clip_near, visibility_order
from lanegraph.sim.scene_objects import box_footprint


def _first_along(footprints, eye, theta):
    d = np.array([np.cos(theta), np.sin(theta)])
    best, best_t = None, np.inf
    for k, f in enumerate(footprints):
        for i in range(len(f)):
            a, b = f[i] - eye, f[(i + 1) % len(f)] - eye
            e = b - a
            den = d[0] * e[1] - d[1] * e[0]
            if abs(den) < 1e-12:
                continue
            t = (a[0] * e[1] - a[1] * e[0]) / den
            u = (a[0] * d[1] - a[1] * d[0]) / den
            if t > 0 and 0 <= u <= 1 and t < best_t:
                best, best_t = k, t
    return best


def test_visibility_order_paints_every_hidden_box_before_the_one_hiding_it():
    rng = np.random.default_rng(0)
    from shapely.geometry import Polygon

    for _ in range(10):
        boxes = []
        for _ in range(2000):
            if len(boxes) == 20:
                break
            c = rng.uniform(-80, 80, 2)
            f = box_footprint(c, rng.uniform(2, 30), rng.uniform(2, 15), rng.uniform(0, np.pi))
            if Polygon(f).distance(Polygon([(-1, -1), (1, -1), (1, 1), (-1, 1)])) < 3 or any(
                    Polygon(f).intersects(Polygon(g)) for g in boxes):
                continue  # disjoint boxes, the eye outside all of them
            boxes.append(f)
        order = visibility_order(boxes, np.zeros(2))
        rank = {k: r for r, k in enumerate(order)}
        assert sorted(order) == list(range(len(boxes)))
        # Along many rays, the first box hit must be painted after every other box the ray crosses.
        for theta in np.linspace(-np.pi, np.pi, 360, endpoint=False):
            hit = _first_along(boxes, np.zeros(2), theta)
            if hit is None:
                continue
            crossed = [k for k in range(len(boxes)) if _first_along([boxes[k]], np.zeros(2), theta) is not None]
            assert all(rank[hit] >= rank[k] for k in crossed)


def test_clip_near_keeps_the_part_in_front():
    quad = np.array([[-1.0, 0, -1.0], [1.0, 0, -1.0], [1.0, 0, 3.0], [-1.0, 0, 3.0]])
    clipped = clip_near(quad, 0.5)
    assert clipped[:, 2].min() >= 0.5 - 1e-12 and len(clipped) == 4
    assert len(clip_near(quad - [0, 0, 10], 0.5)) == 0
