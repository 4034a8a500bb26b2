"""Lane maps as world-frame GeoJSON: written and read back unchanged, bad files refused naming the feature."""

import json

import numpy as np
import pytest

from lanegraph.errors import InputError
from lanegraph.graph.lane_map import WorldLane
from lanegraph.graph.map_files import read_map_geojson, write_map_geojson


def _lanes():
    a = WorldLane(4, np.array([[0.0, 0.0, 0.1], [10.0, 0.0, 0.2]]), 7, 0.8, [9])
    b = WorldLane(9, np.array([[10.0, 0.0, 0.2], [20.0, 5.0, 0.3], [30.0, 5.0, 0.3]]), 3, 0.6, [])
    return [a, b]


def test_a_map_reads_back_as_written(tmp_path):
    path = write_map_geojson(tmp_path / "map.geojson", _lanes(), "drive")
    got = read_map_geojson(path)
    for a, b in zip(got, _lanes()):
        assert (a.id, a.support, a.successors) == (b.id, b.support, b.successors) and a.score == pytest.approx(b.score)
        np.testing.assert_array_equal(a.points, b.points)
    assert json.loads(path.read_text())["properties"]["frame"] == "world"


def test_a_flat_map_lies_on_the_ground_plane(tmp_path):
    collection = json.loads(write_map_geojson(tmp_path / "m.geojson", _lanes(), "d").read_text())
    for f in collection["features"]:
        f["geometry"]["coordinates"] = [c[:2] for c in f["geometry"]["coordinates"]]
    (tmp_path / "flat.geojson").write_text(json.dumps(collection))
    assert all((lane.points[:, 2] == 0).all() for lane in read_map_geojson(tmp_path / "flat.geojson"))


@pytest.mark.parametrize("change, message", [
    (lambda c: c["features"][1]["properties"].update(successors=[5]), r"features\[1\].properties.successors: no lane 5"),
    (lambda c: c["features"][0]["geometry"].update(coordinates=[[0, 0, 0]]), r"features\[0\].geometry.coordinates: expected at least 2"),
    (lambda c: c["features"][0]["geometry"].update(coordinates=[[0, 0, 0], [1, "x", 0]]), r"features\[0\].geometry.coordinates"),
    (lambda c: c["features"][0]["geometry"].update(type="Point"), r"features\[0\].geometry.type: expected LineString"),
    (lambda c: c["features"][1].update(id=4), r"lane ids repeat \(\[4\]\)"),
    (lambda c: c["features"][0].update(id="a"), r"features\[0\].id: expected an integer"),
    (lambda c: c["properties"].update(frame="utm"), r"properties.frame is 'utm'"),
    (lambda c: c.update(type="Feature"), r"expected a GeoJSON FeatureCollection"),
])
def test_a_bad_map_file_is_one_line_naming_the_feature_and_field(tmp_path, change, message):
    collection = json.loads(write_map_geojson(tmp_path / "m.geojson", _lanes(), "d").read_text())
    change(collection)
    (tmp_path / "bad.geojson").write_text(json.dumps(collection).replace("NaN", "null"))
    with pytest.raises(InputError, match=r"bad.geojson: " + message if not message.startswith("lane ids") else message):
        read_map_geojson(tmp_path / "bad.geojson")


def test_another_reader_opens_the_map_shapely_gives_the_same_lanes(tmp_path):
    from shapely.geometry import shape

    collection = json.loads(write_map_geojson(tmp_path / "m.geojson", _lanes(), "d").read_text())
    for feature, lane in zip(collection["features"], _lanes()):
        line = shape(feature["geometry"])
        assert line.geom_type == "LineString" and line.has_z
        assert line.length == pytest.approx(float(np.linalg.norm(np.diff(lane.points[:, :2], axis=0), axis=1).sum()))
        assert feature["properties"]["successors"] == lane.successors
