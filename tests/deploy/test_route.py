import json

import numpy as np
import pytest

from citywalker.deploy.route import Route, RouteError, RouteTracker, load_route
from citywalker.geometry import GeoReference

# Published lengths of one degree on the WGS-84 ellipsoid (metres): latitude / longitude at 0° and 45°.
KNOWN = [(0.0, 110574.3, 111319.5), (45.0, 111132.0, 78846.8)]


@pytest.mark.parametrize("lat0, m_per_deg_lat, m_per_deg_lon", KNOWN)
def test_gps_to_local_known_degree_lengths(lat0, m_per_deg_lat, m_per_deg_lon):
    geo = GeoReference(lat0, 10.0)
    # 0.001° north and east of the reference point (small enough that the tangent plane is exact to cm)
    en = geo.to_local(lat0 + 0.001, 10.001)
    assert en[0] == pytest.approx(m_per_deg_lon * 0.001, abs=0.05)
    assert en[1] == pytest.approx(m_per_deg_lat * 0.001, abs=0.05)
    back = geo.to_latlon(en)
    assert back == pytest.approx([lat0 + 0.001, 10.001], abs=1e-9)


ROUTE = [(40.7306, -73.9866), (40.7310, -73.9866), (40.7310, -73.9860)]


def _write_all(tmp_path):
    csv_p = tmp_path / "r.csv"
    csv_p.write_text("# walk to the park\nlatitude,longitude\n" + "".join(f"{a},{b}\n" for a, b in ROUTE))
    gpx_p = tmp_path / "r.gpx"
    pts = "".join(f'<rtept lat="{a}" lon="{b}"><name>p</name></rtept>' for a, b in ROUTE)
    gpx_p.write_text(
        f'<?xml version="1.0"?><gpx version="1.1" xmlns="http://www.topografix.com/GPX/1/1"><rte>{pts}</rte></gpx>'
    )
    gj_p = tmp_path / "r.geojson"
    line = {"type": "LineString", "coordinates": [[b, a] for a, b in ROUTE]}
    gj_p.write_text(json.dumps({"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": line}]}))
    return csv_p, gpx_p, gj_p


def test_three_formats_give_the_same_route(tmp_path):
    routes = [load_route(p) for p in _write_all(tmp_path)]
    for r in routes:
        np.testing.assert_allclose(r.latlon, ROUTE)
        assert r.geo == GeoReference(*ROUTE[0])
    local = routes[0].local
    np.testing.assert_allclose(local[0], [0, 0], atol=1e-9)
    # 0.0004° north at 40.73° (111,034 m/°) and then 0.0006° east (84,423 m/° at 40.731°)
    assert local[1] == pytest.approx([0.0, 44.41], abs=0.05)
    assert local[2][0] == pytest.approx(50.65, abs=0.05)
    assert routes[0].length == pytest.approx(44.41 + 50.65, abs=0.1)


def test_headerless_csv_and_geojson_points(tmp_path):
    p = tmp_path / "a.csv"
    p.write_text("40.1,-73.0\n40.2,-73.1\n")
    assert load_route(p).latlon.tolist() == [[40.1, -73.0], [40.2, -73.1]]
    g = tmp_path / "b.json"
    feats = [
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [-73.0 - i / 10, 40.1 + i / 10]}}
        for i in range(2)
    ]
    g.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    np.testing.assert_allclose(load_route(g).latlon, [[40.1, -73.0], [40.2, -73.1]])


@pytest.mark.parametrize(
    "name, text, needle",
    [
        ("bad.csv", "lat,lon\n40.1,abc\n", "line 2"),
        ("range.csv", "lat,lon\n95,10\n", "outside"),
        ("half.csv", "lat,foo\n1,2\n", "only one"),
        ("bad.gpx", "<gpx><rte></rte></gpx>", "no <rtept>"),
        ("bad.geojson", '{"type": "Polygon", "coordinates": []}', "unsupported geometry"),
        ("bad.kml", "<kml/>", "unknown route format"),
    ],
)
def test_bad_route_files_name_file_and_problem(tmp_path, name, text, needle):
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(RouteError) as e:
        load_route(p)
    assert name in str(e.value) and needle in str(e.value)


def test_tracker_advances_on_predicted_arrival_only_when_close():
    tr = RouteTracker(np.array([[0.0, 10.0], [10.0, 10.0]]), arrival_radius=5.0, reach_radius=1.0)
    # a confident arrival prediction 9 m away is a false positive: the sub-goal stays
    assert not tr.update(np.array([0.0, 1.0]), 0.95)
    assert tr.index == 0 and tr.rejected_arrivals == 1
    # 4 m away but the policy does not think it has arrived: stays
    assert not tr.update(np.array([0.0, 6.0]), 0.2)
    # 4 m away and arrival predicted: advance
    assert tr.update(np.array([0.0, 6.0]), 0.8)
    assert tr.index == 1 and not tr.done
    np.testing.assert_allclose(tr.goal, [10.0, 10.0])


def test_tracker_reach_radius_and_success_at_last_waypoint():
    tr = RouteTracker(np.array([[0.0, 5.0], [0.0, 20.0]]), arrival_radius=5.0, reach_radius=1.5)
    assert tr.update(np.array([0.5, 4.0]), None)  # 1.1 m: reached without any prediction
    assert tr.index == 1
    assert not tr.update(np.array([0.0, 13.0]), 0.9)  # 7 m from the goal
    assert tr.update(np.array([0.0, 16.0]), 0.9)  # 4 m: arrival predicted within 5 m of the goal → success
    assert tr.done and tr.index == 1
    assert not tr.update(np.array([0.0, 16.0]), 0.9)  # finished routes stay finished


def test_route_validation():
    with pytest.raises(RouteError, match="NaN"):
        Route.from_latlon([(40.0, float("nan"))])
    with pytest.raises(ValueError, match="finite"):
        RouteTracker(np.zeros((1, 2))).update(np.array([np.nan, 0.0]), 0.5)


def _local_route(points) -> Route:
    geo = GeoReference(40.7306, -73.9866)
    return Route.from_latlon(geo.to_latlon(np.asarray(points, dtype=float)), geo)


def test_simplified_keeps_the_corners_and_drops_points_along_straight_legs():
    # an L: 10 m spacing north for 40 m, then east for 30 m; one point 0.3 m off the second leg's line
    pts = [(0, 0), (0, 10), (0, 20), (0, 30), (0, 40), (10, 40), (20, 40.3), (30, 40)]
    route = _local_route(pts)
    kept = route.simplified(0.5).local
    np.testing.assert_allclose(kept, [(0, 0), (0, 40), (30, 40)], atol=1e-6)
    assert route.simplified(0.2).local.shape == (4, 2)  # 0.3 m is more than the tolerance: the bump stays
    with pytest.raises(ValueError, match="tolerance_m"):
        route.simplified(-1.0)


def test_lookahead_target_walks_along_the_leg_and_stops_at_the_sub_goal():
    tr = RouteTracker(np.array([(0.0, 0.0), (0.0, 40.0), (30.0, 40.0)]), target_lookahead_m=15.0)
    assert tr.target(np.array([0.0, 0.0])).tolist() == [0.0, 0.0]  # the start itself is the first sub-goal
    tr.update(np.array([0.0, 0.0]), None)  # reached (within 1.5 m): the leg to (0, 40) begins
    # 2 m right of the line, 10 m along: the target is 15 m further along the line, not beside the robot
    np.testing.assert_allclose(tr.target(np.array([2.0, 10.0])), [0.0, 25.0])
    np.testing.assert_allclose(tr.target(np.array([0.0, 30.0])), [0.0, 40.0])  # never past the corner
    np.testing.assert_allclose(tr.target(np.array([0.0, -5.0])), [0.0, 15.0])  # behind the leg's start
    assert RouteTracker(tr.waypoints).target(np.array([2.0, 10.0])).tolist() == [0.0, 0.0]
    with pytest.raises(ValueError, match="target_lookahead_m"):
        RouteTracker(tr.waypoints, target_lookahead_m=0.0)
