import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.viz.bev_plot import lane_colors, plot_bev, save_bev_plot

# Lane 0 runs straight ahead at x = 5 m; lane 1 continues it to the right (its middle is at (11.25, 31)).
LANES = np.array([[[5.0, 5.0], [5.0, 15.0], [5.0, 25.0]], [[5.0, 25.0], [10.0, 32.0], [20.0, 35.0]]])


def _draw(graph, **kwargs):
    """The rendered picture (H, W, 3) int and a function giving the pixel (row, col) of a point in metres."""
    ax = plot_bev(graph, **kwargs)
    fig = ax.figure
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)
    h = img.shape[0]

    def pixel(x, z):
        x_px, y_px = ax.transData.transform((x, z))
        return int(round(h - y_px)), int(round(x_px))

    title = ax.get_title()
    plt.close(fig)
    return img, pixel, title


def _distance_to(img, rc, color, r: int = 3) -> int:
    """Smallest L1 distance (0…765) of a pixel within r of ``rc`` to ``color`` (RGB 0…255)."""
    patch = img[rc[0] - r:rc[0] + r + 1, rc[1] - r:rc[1] + r + 1].reshape(-1, 3)
    return int(np.min(np.abs(patch - np.asarray(color)).sum(axis=1)))


def _rgb(c) -> np.ndarray:
    return np.round(np.asarray(c) * 255).astype(int)


def test_each_lane_is_drawn_in_its_own_colour_at_its_places():
    img, pixel, title = _draw(LaneGraph(LANES, edges=np.array([[0, 1]])))
    c0, c1 = _rgb(lane_colors(2)[0]), _rgb(lane_colors(2)[1])
    assert np.abs(c0 - c1).sum() > 100  # two colours a swap would show
    for z in (8.0, 15.0, 22.0):
        assert _distance_to(img, pixel(5.0, z), c0) < 40
    # Lane 1 in the lighter colour: no pixel there comes near the darker one (antialiasing only lightens).
    assert _distance_to(img, pixel(11.25, 31.0), c1) < 40 and _distance_to(img, pixel(11.25, 31.0), c0) > 100
    # Where no lane is, neither colour appears.
    for x, z in ((-10.0, 15.0), (15.0, 10.0)):
        assert min(_distance_to(img, pixel(x, z), c, r=5) for c in (c0, c1)) > 100
    assert title == "2 lanes, 1 edges"


def test_the_edge_is_a_dark_arrow_from_the_end_of_one_lane_to_the_start_of_the_next():
    with_edge, pixel, _ = _draw(LaneGraph(LANES, edges=np.array([[0, 1]])))
    without, _, title = _draw(LaneGraph(LANES, edges=np.array([[0, 1]])), show_edges=False)
    assert title == "2 lanes, 1 edges"  # the same title: the pictures differ by the arrow alone
    changed = np.abs(with_edge - without).sum(axis=2) > 60
    rows, cols = np.nonzero(changed)
    assert len(rows) > 30
    # Drawn in black: the pixels the arrow changed are dark where it is opaque.
    assert np.percentile(with_edge[changed].sum(axis=1), 10) < 150
    # From the last third of lane 0 to the first third of lane 1: an arc (rad 0.35, so it bulges at most
    # 0.175 × its chord aside) with its arrowhead — not, say, from lane 1 back to lane 0.
    start, end = LaneGraph(LANES).sample_points(60)[0][40], LaneGraph(LANES).sample_points(60)[1][20]
    (r0, c0), (r1, c1) = pixel(*start), pixel(*end)
    margin = 0.25 * np.hypot(r1 - r0, c1 - c0) + 6
    assert rows.min() >= min(r0, r1) - margin and rows.max() <= max(r0, r1) + margin
    assert cols.min() >= min(c0, c1) - margin and cols.max() <= max(c0, c1) + margin
    # A self-loop is not drawn (nor counted).
    loop, _, title = _draw(LaneGraph(LANES, edges=np.array([[1, 1]])))
    no_edges, _, title_none = _draw(LaneGraph(LANES))
    assert np.array_equal(loop, no_edges) and title == title_none == "2 lanes, 0 edges"


def test_scores_fade_lanes_and_min_score_hides_them():
    c0 = _rgb(lane_colors(2)[0])
    sure, pixel, _ = _draw(LaneGraph(LANES, scores=np.array([1.0, 1.0])))
    unsure, _, _ = _draw(LaneGraph(LANES, scores=np.array([0.0, 1.0])))
    faded = np.round(0.35 * c0 + 0.65 * 255).astype(int)  # alpha 0.35 over white
    at = pixel(5.0, 15.0)
    assert _distance_to(sure, at, c0) < 40 and _distance_to(unsure, at, c0) > 150
    assert _distance_to(unsure, at, faded) < 40
    hidden, _, title = _draw(LaneGraph(LANES, scores=np.array([0.2, 0.9])), min_score=0.5)
    assert title == "1 lanes, 0 edges"
    assert _distance_to(hidden, at, c0) > 100 and _distance_to(hidden, at, faded) > 60


def test_the_reference_is_drawn_underneath_in_light_grey():
    ref = LaneGraph(np.array([[[-10.0, 5.0], [-10.0, 15.0], [-10.0, 25.0]]]))
    img, pixel, _ = _draw(LaneGraph(LANES), reference=ref)
    plain, _, _ = _draw(LaneGraph(LANES))
    grey = _rgb([0.82] * 3)
    assert _distance_to(img, pixel(-10.0, 15.0), grey) < 15 and _distance_to(plain, pixel(-10.0, 15.0), grey) > 30


def test_empty_graph_and_saving(tmp_path):
    save_bev_plot(LaneGraph.empty(), tmp_path / "empty.png", half_fov_rad=0.5, reference=LaneGraph.empty())
    assert (tmp_path / "empty.png").stat().st_size > 1000
    import cv2

    picture = cv2.imread(str(tmp_path / "empty.png"))
    assert picture is not None and picture.shape[0] > 300 and picture.shape[1] > 300
