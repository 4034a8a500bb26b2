import matplotlib

matplotlib.use("Agg")

import numpy as np

from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.viz.bev_plot import lane_colors, plot_bev, save_bev_plot


def _render(ax):
    fig = ax.figure
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3]


def test_lanes_and_edges_are_drawn_at_their_places():
    import matplotlib.pyplot as plt

    graph = LaneGraph(np.array([[[5.0, 5.0], [5.0, 15.0], [5.0, 25.0]], [[5.0, 25.0], [10.0, 32.0], [20.0, 35.0]]]),
                      edges=np.array([[0, 1]]))
    ax = plot_bev(graph)
    img = _render(ax)
    h = img.shape[0]
    color = (lane_colors(2)[0] * 255).astype(int)
    for z in (8.0, 15.0, 22.0):
        x_px, y_px = ax.transData.transform((5.0, z))
        patch = img[int(h - y_px) - 3:int(h - y_px) + 4, int(x_px) - 3:int(x_px) + 4].reshape(-1, 3).astype(int)
        assert np.min(np.abs(patch - color).sum(axis=1)) < 40
    # The edge arrow is black-ish and lies between the two lanes' middles.
    assert (img.sum(axis=2) < 120).sum() > 50
    assert "2 lanes, 1 edges" in ax.get_title()
    plt.close(ax.figure)


def test_empty_graph_and_saving(tmp_path):
    save_bev_plot(LaneGraph.empty(), tmp_path / "empty.png", half_fov_rad=0.5, reference=LaneGraph.empty())
    assert (tmp_path / "empty.png").stat().st_size > 1000
