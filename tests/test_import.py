"""lpmav import: map_server pixel rules, the cleaning (walls, gaps), DXF/GeoJSON, errors, CLI."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
import shapely.ops
import yaml
from shapely.geometry import LineString, Polygon

import lpmav
from lpmav import cli, mapimport, mission
from lpmav.errors import MapError
from lpmav.mapimport import grid
from lpmav.mapimport.geojson import enu

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
import gen_floor_drawings as drawings
import gen_office_grid as office_gen

MAPS = ROOT / "missions" / "maps"


def _meta(**kw: object) -> grid.GridMeta:
    base = {"image": "m.pgm", "resolution": 0.05, "origin": [0, 0, 0], "negate": 0,
            "occupied_thresh": 0.65, "free_thresh": 0.196}
    base.update(kw)
    return grid.parse_meta(base, "m.yaml")


# --- map_server semantics --------------------------------------------------------------------

def test_trinary_values_as_map_server() -> None:
    px = np.array([[254, 205, 0, 128]], np.uint8)
    assert grid.occupancy(px, _meta()).tolist() == [[0, -1, 100, -1]]
    # negate: black is free, and grey 205 (occ = shade = 0.80) is occupied
    assert grid.occupancy(px, _meta(negate=1)).tolist() == [[100, 100, 0, -1]]
    # nav2's map_saver default free_thresh 0.25 reads grey 205 as free (occ 0.196 < 0.25)
    assert grid.occupancy(px, _meta(free_thresh=0.25)).tolist() == [[0, 0, 100, -1]]


def test_scale_and_raw_modes() -> None:
    px = np.array([[255, 0, 153]], np.uint8)
    # occ of 153 = 0.4: (0.4 - 0.196) / (0.65 - 0.196) * 100 = 44.9 -> 45
    assert grid.occupancy(px, _meta(mode="scale")).tolist() == [[0, 100, 45]]
    rgba = np.array([[[255, 255, 255, 255], [255, 255, 255, 0]]], np.uint8)
    assert grid.occupancy(rgba, _meta(mode="scale")).tolist() == [[0, -1]]
    raw = np.array([[0, 100, 101, 255]], np.uint8)
    assert grid.occupancy(raw, _meta(mode="raw")).tolist() == [[0, 100, -1, -1]]


def test_trinary_averages_opacity_in() -> None:
    """map_server averages (255 - transparency) with the colour in trinary mode."""
    rgba = np.array([[[255, 255, 255, 0]]], np.uint8)   # white, fully transparent
    # shade = (1 + 1 + 1 + 0) / 4 = 0.75, occ 0.25: between the thresholds -> unknown
    assert grid.occupancy(rgba, _meta()).tolist() == [[-1]]


@pytest.mark.parametrize("change, message", [
    ({"occupied_thresh": 1.5}, "m.yaml: occupied_thresh: expected a probability in [0, 1], got 1.5"),
    ({"free_thresh": 0.7}, "m.yaml: free_thresh 0.7 must be below occupied_thresh 0.65"),
    ({"resolution": 0}, "m.yaml: resolution: expected metres per pixel > 0, got 0"),
    ({"origin": [0, 0]}, "m.yaml: origin: expected [x, y, yaw] (3 numbers)"),
    ({"mode": "fancy"}, "m.yaml: mode: expected trinary, scale or raw, got 'fancy'"),
    ({"negate": 2}, "m.yaml: negate: expected 0 or 1, got 2"),
])
def test_bad_map_yaml(change: dict[str, object], message: str) -> None:
    with pytest.raises(MapError) as e:
        _meta(**change)
    assert str(e.value) == message


def test_origin_and_yaw_place_the_pixels(tmp_path: Path) -> None:
    """A free 20 x 10 px block at 0.1 m, origin (2, 3) turned 90 deg: x -> north."""
    img = np.zeros((10, 20), np.uint8)
    img[:, :] = 254
    office_gen.write_pgm(tmp_path / "m.pgm", img)
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.1\norigin: [2.0, 3.0, 1.5707963267948966]\n"
                                     "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    src = mapimport.read(tmp_path / "m.yaml", mapimport.ImportOptions())
    minx, miny, maxx, maxy = src.free.bounds
    assert (minx, miny, maxx, maxy) == pytest.approx((1.0, 3.0, 2.0, 5.0), abs=1e-9)


# --- the generated office floor --------------------------------------------------------------

@pytest.fixture(scope="module")
def office(tmp_path_factory: pytest.TempPathFactory) -> tuple[office_gen.Office, Path]:
    d = tmp_path_factory.mktemp("office")
    o = office_gen.office()
    office_gen.write_pgm(d / "office.pgm", o.image)
    (d / "office.yaml").write_text(office_gen.map_yaml("office.pgm"))
    return o, d / "office.yaml"


def _import(path: Path, **kw: object) -> mapimport.Imported:
    options = mapimport.ImportOptions(**kw)  # type: ignore[arg-type]
    return mapimport.import_map(mapimport.read(path, options), options)


def _expected_free(o: office_gen.Office, min_gap: float) -> Polygon:
    blocked = [shapely.box(*r) for r in o.walls + o.unknown]
    blocked += [shapely.box(*g.fill) for g in o.gaps if g.width_m < min_gap]
    return shapely.box(*o.interior).difference(shapely.union_all(blocked))


def test_shipped_office_map_is_the_generators(office: tuple[office_gen.Office, Path]) -> None:
    o, _ = office
    shipped = (MAPS / "office_slam.pgm").read_bytes()
    assert shipped.endswith(o.image.tobytes()) and o.image.shape[1] >= 600 and o.image.shape[0] >= 400


def test_office_walls_within_a_pixel_and_the_tolerance(office: tuple[office_gen.Office, Path]) -> None:
    """Hausdorff distance between the imported walls and the generator's true walls."""
    o, path = office
    imp = _import(path, goal=o.goal)
    free, truth = imp.cleaned.free, _expected_free(o, imp.options.min_gap_m)
    # one pixel of ragged wall plus the tolerance
    limit = office_gen.RES_M + imp.options.tolerance_m
    assert free.boundary.hausdorff_distance(truth.boundary) <= limit
    assert free.symmetric_difference(truth).area < 0.02 * truth.area
    assert len(free.interiors) == len(truth.interiors)


@pytest.mark.parametrize("min_gap", [0.4, 0.7, 0.95, 1.2])
def test_gaps_closed_iff_narrower_than_min_gap(office: tuple[office_gen.Office, Path],
                                               min_gap: float) -> None:
    o, path = office
    imp = _import(path, goal=o.goal, min_gap_m=min_gap, clearance_m=0.1)
    free = imp.cleaned.free
    for g in o.gaps:
        across = LineString([g.a, g.b])
        mid = across.interpolate(0.5, normalized=True)
        if g.width_m < min_gap:
            assert not free.contains(mid), f"{g.name} ({g.width_m} m) survived --min-gap {min_gap}"
        elif min_gap <= office_gen.DOOR_M:     # (else the goal's office is all that is kept)
            # the faces are ragged by a pixel and simplified: judge the gap inside that band
            band = office_gen.RES_M + imp.options.tolerance_m
            inner = shapely.ops.substring(across, band, across.length - band)
            assert free.covers(inner), f"{g.name} ({g.width_m} m) was closed at --min-gap {min_gap}"
    doors_open = min_gap <= office_gen.DOOR_M
    # with the doors closed the goal's office is alone: the corridor is dropped
    assert (free.area > 500) == doors_open


def test_goal_in_a_closed_gap_or_obstacle(office: tuple[office_gen.Office, Path]) -> None:
    o, path = office
    slot = next(g for g in o.gaps if g.name == "cabinet slot")
    x = (slot.fill[0] + slot.fill[2]) / 2
    with pytest.raises(MapError, match=r"office.yaml: goal \[.*\] is in a passage narrower than "
                       r"--min-gap 0.7 m \(closed as too narrow for the vehicle\)"):
        _import(path, goal=(x, (slot.fill[1] + slot.fill[3]) / 2))
    wall = o.walls[0]
    with pytest.raises(MapError, match=r"is in an obstacle \(occupied or unknown space\)"):
        _import(path, goal=((wall[0] + wall[2]) / 2, (wall[1] + wall[3]) / 2))
    with pytest.raises(MapError, match=r"is 0.\d\d m from a wall; the vehicle needs 0.25 m"):
        _import(path, goal=(o.interior[0] + 0.15, 5.0))


def test_too_many_vertices_names_the_option(office: tuple[office_gen.Office, Path],
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    o, path = office
    monkeypatch.setattr(mission, "MAX_VERTICES", 50)
    with pytest.raises(MapError, match=r"vertices after simplification; a mission allows 50: "
                       r"raise --tolerance"):
        _import(path, goal=o.goal)


def test_missing_image_and_no_free_space(tmp_path: Path) -> None:
    (tmp_path / "m.yaml").write_text("image: gone.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n"
                                     "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    with pytest.raises(MapError, match=r"^m.yaml: image: .*gone.pgm does not exist$"):
        _import(tmp_path / "m.yaml")
    office_gen.write_pgm(tmp_path / "gone.pgm", np.zeros((10, 10), np.uint8))
    with pytest.raises(MapError, match=r"^m.yaml: no free space in the map"):
        _import(tmp_path / "m.yaml")


def test_office_mission_loads_and_says_what_was_done(office: tuple[office_gen.Office, Path],
                                                      tmp_path: Path) -> None:
    o, path = office
    out = tmp_path / "office.yaml"
    assert cli.main(["import", str(path), "-o", str(out), "--goal", f"{o.goal[0]},{o.goal[1]}",
                     "--plot", str(tmp_path / "p.png")]) == 0
    text = out.read_text()
    assert text.startswith("# Imported by 'lpmav import' from office.yaml: office.pgm, 680 x 460 px")
    assert "closed" in text and "simplified within 0.075 m" in text
    m = mission.load(out)
    assert m.cells is None and m.objective == mission.Goal(o.goal)
    assert (tmp_path / "p.png").stat().st_size > 10_000


# --- drawings ---------------------------------------------------------------------------------

def test_dxf_within_a_centimetre_of_the_drawing() -> None:
    imp = _import(MAPS / "floor_plan.dxf", goal=drawings.FLOOR_GOAL)
    truth = drawings.floor_truth()
    assert imp.cleaned.free.boundary.hausdorff_distance(truth.boundary) <= 0.01
    assert "read every layer (COLUMNS (3), FURNITURE (1), WALLS (5))" in imp.header


def test_dxf_layers_choose_what_is_read() -> None:
    imp = _import(MAPS / "floor_plan.dxf", goal=drawings.FLOOR_GOAL, layers=("WALLS", "COLUMNS"))
    assert len(imp.cleaned.free.interiors) == 3          # three columns, no counter
    with pytest.raises(MapError, match=r"--layers: no geometry on layer 'WALL'; the file's layers: "
                       r"COLUMNS \(3\), FURNITURE \(1\), WALLS \(5\)"):
        _import(MAPS / "floor_plan.dxf", layers=("WALL",))


def test_dxf_without_units_needs_scale(tmp_path: Path) -> None:
    import ezdxf
    doc = ezdxf.new(setup=False)
    doc.header["$INSUNITS"] = 0
    doc.modelspace().add_lwpolyline([(0, 0), (400, 0), (400, 300), (0, 300)], close=True)
    doc.saveas(tmp_path / "a.dxf")
    with pytest.raises(MapError, match=r"\$INSUNITS is 0 \(no length unit\); give --scale"):
        _import(tmp_path / "a.dxf")
    imp = _import(tmp_path / "a.dxf", scale=0.01)
    assert imp.cleaned.free.area == pytest.approx(12.0)


@pytest.mark.parametrize("name, extra", [("yard.geojson", {}),
                                         ("yard_lonlat.geojson",
                                          {"origin_latlon": drawings.YARD_ORIGIN})])
def test_geojson_within_a_centimetre(name: str, extra: dict[str, object]) -> None:
    imp = _import(MAPS / name, goal=drawings.YARD_GOAL, **extra)
    truth = drawings.yard_truth()
    assert imp.cleaned.free.boundary.hausdorff_distance(truth.boundary) <= 0.01
    assert len(imp.cleaned.free.interiors) == 3


def test_geojson_lonlat_needs_an_origin() -> None:
    with pytest.raises(MapError, match=r"yard_lonlat.geojson: features\[0\]: coordinates are "
                       r"longitude/latitude; give --origin-latlon LAT,LON"):
        _import(MAPS / "yard_lonlat.geojson")


def test_geojson_one_polygon(tmp_path: Path) -> None:
    poly = {"type": "Polygon", "coordinates": [[[0, 0], [9, 0], [9, 9], [0, 0]]]}
    two = {"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": poly}] * 2}
    (tmp_path / "two.geojson").write_text(json.dumps(two))
    with pytest.raises(MapError, match="expected exactly one Polygon or MultiPolygon feature, "
                       r"found 2 \(merge them into one MultiPolygon\)"):
        _import(tmp_path / "two.geojson")


def test_enu_is_metric() -> None:
    """1e-5 degree of latitude is 1.11 m; a tangent plane keeps distances at building scale."""
    (e, n), = enu([(4.3571, 52.01161)], (52.0116, 4.3571))
    assert e == pytest.approx(0.0, abs=1e-6) and n == pytest.approx(1.113, abs=1e-3)


# --- command line -----------------------------------------------------------------------------

def test_cli_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["import", str(tmp_path / "none.yaml"), "-o", str(tmp_path / "o.yaml")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: none.yaml: ") and err.count("\n") == 1
    assert cli.main(["import", str(tmp_path / "x.txt"), "-o", str(tmp_path / "o.yaml")]) == 2
    assert "expected a ROS map_server map.yaml, a .dxf" in capsys.readouterr().err


def test_help_ends_with_examples(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        cli.main(["import", "--help"])
    assert "exit status: 0 ok, 2 bad map" in capsys.readouterr().out.strip().splitlines()[-1]


def test_written_mission_is_yaml_with_flow_vertices(tmp_path: Path) -> None:
    out = tmp_path / "yard.yaml"
    assert cli.main(["import", str(MAPS / "yard.geojson"), "-o", str(out), "--patrol", "2,2",
                     "18,2", "3,22"]) == 0
    data = yaml.safe_load(out.read_text())
    assert data["objective"] == {"patrol": [[2.0, 2.0], [18.0, 2.0], [3.0, 22.0]]}
    assert data["map"]["cells"] == "auto"


# --- the imported drawings plan and simulate ---------------------------------------------------

@pytest.mark.parametrize("name, goal, starts", [
    ("floor_plan.dxf", drawings.FLOOR_GOAL, drawings.FLOOR_STARTS),
    ("yard.geojson", drawings.YARD_GOAL, drawings.YARD_STARTS)])
def test_imported_drawing_plans_and_simulates(tmp_path: Path, name: str,
                                              goal: tuple[float, float],
                                              starts: tuple[tuple[float, float], ...]) -> None:
    """Imported as it is, planned with the default objective; the sim reaches the goal from
    every start (a grid over every cell) without touching a wall."""
    out, gains = tmp_path / "m.yaml", tmp_path / "m.gains.json"
    assert cli.main(["import", str(MAPS / name), "-o", str(out), "--goal",
                     f"{goal[0]},{goal[1]}"]) == 0
    world = tmp_path / "m.world.yaml"
    assert cli.main(["plan", str(out), "-o", str(gains), "--export-cells", str(world), "-q"]) == 0
    assert cli.main(["sim", str(gains), "-q"]) == 0
    # the exported world holds the table's cells, also when the planner refined them
    table = lpmav.load_gains(gains)
    assert [tuple(c) for c in mission.load(world).cells or ()] == [c.vertices for c in table.cells]


def test_imported_office_grid_plans_and_simulates(tmp_path: Path) -> None:
    """Issue 13's criterion: the generated office grid, imported as it is, plans with the
    default objective and the sim reaches the goal from every start (a grid over every cell)
    without entering the clearance band. It failed from 5 of 615 starts: two layer quads met
    on a room corner's bisector, and a run riding one wall's barrier into the corner crossed
    into the other's band (0.22 m of 0.25); corner cells hold both walls now."""
    out, gains = tmp_path / "office.yaml", tmp_path / "office.gains.json"
    assert cli.main(["import", str(MAPS / "office_slam.yaml"), "-o", str(out),
                     "--goal", "26,3"]) == 0
    assert cli.main(["plan", str(out), "-o", str(gains), "-q"]) == 0
    assert cli.main(["sim", str(gains), "-q"]) == 0
