"""hecal.vision.targets: specs from YAML, object-point geometry, the texture, and plain OpenCV round trips.

The round trips render :meth:`TargetSpec.texture` fronto-parallel, detect it with OpenCV alone and
check that every detected feature lies where ``object_points`` says (mapped to texture pixels by
the texture's own convention: pixel ``(u, v)``'s centre is at ``corner_xy + (u + 0.5, v + 0.5) /
pixels_per_m``) and carries the id the spec gives it.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from hecal.errors import BadInputError, BadInputFileError
from hecal.vision.drawing import texture_image
from hecal.vision.targets import TARGET_TYPES, TargetSpec, load_target

#: One small spec of each type; every length a whole number of pixels at PPM.
SPECS = {
    "charuco": dict(type="charuco", columns=5, rows=7, square_size_m=0.03, marker_size_m=0.022),
    "chessboard": dict(type="chessboard", columns=7, rows=10, square_size_m=0.024),
    "circles": dict(type="circles", columns=6, rows=8, square_size_m=0.025, circle_diameter_m=0.0125),
    "asymmetric-circles": dict(type="asymmetric-circles", columns=4, rows=11, square_size_m=0.04,
                               circle_diameter_m=0.015),
    "aruco-grid": dict(type="aruco-grid", columns=4, rows=5, marker_size_m=0.028, marker_separation_m=0.006),
    "apriltag-grid": dict(type="apriltag-grid", columns=4, rows=5, marker_size_m=0.028, marker_separation_m=0.006),
}
PPM = 4000.0  # texture pixels per metre (4 px/mm)


def spec_of(kind: str, **changes) -> TargetSpec:
    return TargetSpec(**{**SPECS[kind], **changes})


def to_pixels(spec: TargetSpec, xy_target: np.ndarray, corner: np.ndarray, ppm: float = PPM) -> np.ndarray:
    """Target-frame xy (m) -> continuous texture pixel coordinates (OpenCV: pixel centres at integers)."""
    return (np.asarray(xy_target)[..., :2] - corner) * ppm - 0.5


def sample(image: np.ndarray, spec: TargetSpec, xy_target, corner) -> int:
    u, v = np.round(to_pixels(spec, np.asarray(xy_target, dtype=float), corner)).astype(int)
    return int(image[v, u])


def opencv_xy(spec: TargetSpec, x: float, y: float) -> np.ndarray:
    """An OpenCV board-frame point in the spec's target frame."""
    return spec.opencv_to_target(np.array([x, y, 0.0]))[:2]


# ------------------------------------------------------------------------------------------ loading
def test_the_fixture_covers_every_type():
    assert set(SPECS) == set(TARGET_TYPES)


@pytest.mark.parametrize("kind", TARGET_TYPES)
def test_each_type_loads_from_yaml(tmp_path, kind):
    import yaml

    path = tmp_path / f"my-{kind}.yaml"
    path.write_text(yaml.safe_dump(SPECS[kind]), encoding="utf-8")
    spec = TargetSpec.load(path)
    assert spec == TargetSpec(**SPECS[kind])
    assert spec.type == kind and spec.name == f"my-{kind}"
    for how in (path, str(path), SPECS[kind], spec):
        assert load_target(how) == spec
    again = TargetSpec.load(spec.save(tmp_path / "again.yaml"))
    assert again == spec
    assert spec.describe().split()[0] in ("ChArUco", "chessboard", "circle", "asymmetric", "ArUco", "AprilTag")


def test_a_name_in_the_file_wins_over_the_file_name(tmp_path):
    path = tmp_path / "file.yaml"
    path.write_text("type: chessboard\ncolumns: 4\nrows: 5\nsquare_size_m: 0.02\nname: bench board\n")
    assert TargetSpec.load(path).name == "bench board"


def test_defaults_of_the_spec():
    spec = TargetSpec(type="charuco", marker_size_m=0.03)
    assert (spec.columns, spec.rows, spec.square_size_m, spec.origin) == (5, 7, 0.04, "corner")
    assert spec.dictionary_name == "DICT_6X6_250"
    assert spec_of("apriltag-grid").dictionary_name == "DICT_APRILTAG_36h11"
    assert spec_of("chessboard").board is None and spec_of("circles").aruco_dictionary is None


# ------------------------------------------------------------------------------------------ geometry
EXPECTED_COUNTS = {"charuco": 4 * 6, "chessboard": 6 * 9, "circles": 6 * 8, "asymmetric-circles": 4 * 11,
                   "aruco-grid": 4 * 4 * 5, "apriltag-grid": 4 * 4 * 5}


@pytest.mark.parametrize("kind", TARGET_TYPES)
def test_object_point_count_and_plane(kind):
    spec = spec_of(kind)
    assert spec.object_points.shape == (EXPECTED_COUNTS[kind], 3)
    assert spec.feature_count == EXPECTED_COUNTS[kind]
    assert np.all(spec.object_points[:, 2] == 0)


@pytest.mark.parametrize("kind", ["charuco", "chessboard", "circles"])
def test_grid_spacing_is_the_square_size(kind):
    spec = spec_of(kind)
    nx = spec.columns - (0 if kind == "circles" else 1)
    grid = spec.object_points.reshape(-1, nx, 3)  # ids run along x first, then down the rows
    s = spec.square_size_m
    assert np.allclose(np.diff(grid[:, :, 0], axis=1), s, atol=1e-7)
    assert np.allclose(np.diff(grid[:, :, 1], axis=0), s, atol=1e-7)
    assert np.allclose(np.diff(grid[:, :, 1], axis=1), 0, atol=1e-7)


def test_charuco_points_are_opencvs_inner_corners():
    spec = spec_of("charuco")
    assert np.allclose(spec.object_points, np.asarray(spec.board.getChessboardCorners()).reshape(-1, 3))
    assert np.allclose(spec.object_points[0], [0.03, 0.03, 0], atol=1e-7)  # corner origin: the board's outer corner


def test_chessboard_origin_is_the_first_inner_corner():
    assert np.allclose(spec_of("chessboard").object_points[0], 0)


def test_asymmetric_circle_grid_rows():
    spec = spec_of("asymmetric-circles")
    s = spec.square_size_m
    rows = spec.object_points.reshape(spec.rows, spec.columns, 3)
    assert np.allclose(np.diff(rows[:, :, 0], axis=1), s)  # s apart within a row
    assert np.allclose(np.diff(rows[:, 0, 1]), s / 2)  # rows s/2 apart
    assert np.allclose(rows[1::2, 0, 0] - rows[0::2, 0, 0][: len(rows[1::2])], s / 2)  # every other row shifted


@pytest.mark.parametrize("kind", ["aruco-grid", "apriltag-grid"])
def test_marker_grid_corners(kind):
    spec = spec_of(kind)
    m, g = spec.marker_size_m, spec.marker_separation_m
    corners = spec.object_points.reshape(-1, 4, 3)  # id = marker id * 4 + corner index
    assert np.allclose(corners[:, 1] - corners[:, 0], [m, 0, 0], atol=1e-7)
    assert np.allclose(corners[:, 3] - corners[:, 0], [0, m, 0], atol=1e-7)
    assert np.allclose(corners[:, 2] - corners[:, 0], [m, m, 0], atol=1e-7)
    assert np.allclose(corners[1, 0] - corners[0, 0], [m + g, 0, 0], atol=1e-7)
    assert np.allclose(corners[spec.columns, 0] - corners[0, 0], [0, m + g, 0], atol=1e-7)


@pytest.mark.parametrize("kind", TARGET_TYPES)
def test_origin_center_puts_the_bounding_box_centre_at_zero(kind):
    corner, centre = spec_of(kind), spec_of(kind, origin="center")
    lo, hi = centre.object_points.min(axis=0), centre.object_points.max(axis=0)
    assert np.allclose((lo + hi) / 2, 0, atol=1e-7)
    shift = corner.object_points - centre.object_points
    assert np.allclose(shift, shift[0], atol=1e-9) and shift[0, 2] == 0  # a pure translation in the plane
    _, corner_a = texture_image(corner, PPM)
    _, corner_b = texture_image(centre, PPM)
    assert np.allclose(corner_a - corner_b, shift[0, :2])  # the texture moves with the frame


@pytest.mark.parametrize("kind", TARGET_TYPES)
def test_pattern_size_and_bounds(kind):
    spec = spec_of(kind)
    lo, hi = spec.pattern_bounds_opencv
    assert np.allclose(spec.pattern_size_m, hi - lo)
    pts = spec._feature_points_opencv[:, :2]
    assert np.all(pts >= lo - 1e-7) and np.all(pts <= hi + 1e-7)  # OpenCV keeps float32
    expected = {"charuco": (0.15, 0.21), "chessboard": (0.168, 0.24), "circles": (0.1375, 0.1875),
                "asymmetric-circles": (0.155, 0.215), "aruco-grid": (0.13, 0.164), "apriltag-grid": (0.13, 0.164)}
    assert np.allclose(spec.pattern_size_m, expected[kind])


def test_min_features():
    assert spec_of("charuco").min_features == 6
    assert spec_of("chessboard").min_features == spec_of("chessboard").feature_count


# ------------------------------------------------------------------------------------------ texture
@pytest.mark.parametrize("kind", TARGET_TYPES)
@pytest.mark.parametrize("origin", ["corner", "center"])
def test_texture_size_and_white_margin(kind, origin):
    spec = spec_of(kind, origin=origin)
    image, corner = texture_image(spec, PPM)
    w, h = (spec.pattern_size_m + 2 * spec.margin_m) * PPM
    assert image.dtype == np.uint8 and image.shape == (round(h), round(w))
    border = round(spec.margin_m * PPM)
    for strip in (image[:border], image[-border:], image[:, :border], image[:, -border:]):
        assert strip.min() == 255
    lo, _ = spec.pattern_bounds_opencv
    assert np.allclose(corner, opencv_xy(spec, *(lo - spec.margin_m)))


@pytest.mark.parametrize("origin", ["corner", "center"])
def test_chessboard_texture_squares(origin):
    spec = spec_of("chessboard", origin=origin)
    image, corner = texture_image(spec, PPM)
    s = spec.square_size_m
    for j in range(spec.rows):
        for i in range(spec.columns):
            # square (i, j) spans OpenCV x in [(i - 1) s, i s]: the first inner corner is the origin
            value = sample(image, spec, opencv_xy(spec, (i - 0.5) * s, (j - 0.5) * s), corner)
            assert value == (0 if (i + j) % 2 == 0 else 255), (i, j)


@pytest.mark.parametrize("legacy,rows", [(False, 7), (False, 6), (True, 6), (True, 7)])
def test_charuco_texture_squares(legacy, rows):
    spec = spec_of("charuco", rows=rows, legacy_pattern=legacy)
    image, corner = texture_image(spec, PPM)
    s = spec.square_size_m
    shifted = legacy and rows % 2 == 0  # OpenCV's pre-4.6 layout, only for an even number of rows
    for j in range(spec.rows):
        for i in range(spec.columns):
            black = (i + j + shifted) % 2 == 0
            value = sample(image, spec, opencv_xy(spec, (i + 0.5) * s, (j + 0.5) * s), corner)
            if black:
                assert value == 0, (i, j)
            else:  # a white square with its marker: white ring, black marker border
                ring = sample(image, spec, opencv_xy(spec, (i + 0.02) * s, (j + 0.5) * s), corner)
                edge = (s - spec.marker_size_m) / 2 + spec.marker_size_m / 16
                border = sample(image, spec, opencv_xy(spec, i * s + edge, (j + 0.5) * s), corner)
                assert (ring, border) == (255, 0), (i, j)


@pytest.mark.parametrize("kind", ["circles", "asymmetric-circles"])
def test_circle_texture(kind):
    spec = spec_of(kind)
    image, corner = texture_image(spec, PPM)
    r = spec.circle_diameter_m / 2
    for p in spec.object_points:
        assert sample(image, spec, p, corner) == 0
        assert sample(image, spec, p[:2] + [0.9 * r, 0], corner) == 0
        assert sample(image, spec, p[:2] + [1.2 * r, 0], corner) == 255


@pytest.mark.parametrize("kind", ["aruco-grid", "apriltag-grid"])
def test_marker_grid_texture(kind):
    spec = spec_of(kind)
    image, corner = texture_image(spec, PPM)
    cell = spec.marker_size_m / (spec.aruco_dictionary.markerSize + 2)
    g = spec.marker_separation_m
    for c0 in spec.object_points[0::4]:
        assert sample(image, spec, c0[:2] + [cell / 2, cell / 2], corner) == 0  # black marker border
        assert sample(image, spec, c0[:2] - [g / 2, g / 2], corner) == 255  # the gap (or margin) is white


# ------------------------------------------------------------------------------------------ OpenCV round trip
def _aruco_detector(spec):
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(spec.aruco_dictionary, params)


def detect(spec: TargetSpec, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(ids, pixels)`` found by plain OpenCV, ids in the spec's numbering."""
    if spec.type == "charuco":
        corners, ids, _, _ = cv2.aruco.CharucoDetector(spec.board).detectBoard(image)
        assert ids is not None
        return ids.ravel(), corners.reshape(-1, 2)
    if spec.type == "chessboard":
        found, corners = cv2.findChessboardCornersSB(image, (spec.columns - 1, spec.rows - 1))
        assert found
        # With an odd and an even number of squares the board has one orientation, and
        # findChessboardCornersSB numbers it from the inner corner whose outer square is white;
        # hecal's (and OpenCV's pattern generator's) ids start at the black square (0, 0), so they
        # run the other way.
        n = len(corners)
        return np.arange(n)[::-1], corners.reshape(-1, 2)
    if spec.type in ("circles", "asymmetric-circles"):
        flags = cv2.CALIB_CB_SYMMETRIC_GRID if spec.type == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID
        found, centres = cv2.findCirclesGrid(image, (spec.columns, spec.rows), flags=flags)
        assert found
        return np.arange(len(centres)), centres.reshape(-1, 2)
    corners, marker_ids, _ = _aruco_detector(spec).detectMarkers(image)
    assert marker_ids is not None
    ids = (4 * marker_ids.reshape(-1, 1) + np.arange(4)).ravel()
    return ids, np.concatenate([c.reshape(4, 2) for c in corners])


ROUND_TRIPS = [
    ("charuco", {}), ("charuco", {"rows": 6, "legacy_pattern": True}), ("charuco", {"origin": "center"}),
    ("chessboard", {}), ("chessboard", {"origin": "center"}),
    ("circles", {}), ("asymmetric-circles", {}), ("asymmetric-circles", {"origin": "center"}),
    ("aruco-grid", {}), ("apriltag-grid", {}), ("apriltag-grid", {"origin": "center"}),
]


@pytest.mark.parametrize("kind,changes", ROUND_TRIPS, ids=[f"{k}-{'-'.join(map(str, c.values()))}"
                                                           for k, c in ROUND_TRIPS])
def test_opencv_finds_every_feature_where_the_spec_puts_it(kind, changes):
    spec = spec_of(kind, **changes)
    image, corner = texture_image(spec, PPM)
    ids, pixels = detect(spec, image)
    assert sorted(ids.tolist()) == list(range(spec.feature_count))  # every feature, each once
    expected = to_pixels(spec, spec.object_points[ids], corner)
    assert np.abs(pixels - expected).max() < 0.5


def test_classic_chessboard_detector_follows_the_spec_order_on_the_upright_texture():
    spec = spec_of("chessboard")
    image, corner = texture_image(spec, PPM)
    found, corners = cv2.findChessboardCorners(image, (spec.columns - 1, spec.rows - 1))
    assert found
    corners = cv2.cornerSubPix(image, corners, (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 0.01))
    assert np.abs(corners.reshape(-1, 2) - to_pixels(spec, spec.object_points, corner)).max() < 0.5


def test_a_charuco_board_seen_with_the_wrong_layout_is_not_found_whole():
    # legacy_pattern matters: a pre-4.6 board (even rows) read as a current one gives no corners
    printed = spec_of("charuco", rows=6, legacy_pattern=True)
    image, _ = texture_image(printed, PPM)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(spec_of("charuco", rows=6).board).detectBoard(image)
    assert ids is None or len(ids) < printed.feature_count


# ------------------------------------------------------------------------------------------ bad specs
CHARUCO = "type: charuco\ncolumns: 5\nrows: 7\n"
BAD_SPECS = [
    ("unknown-type", "type: dartboard\nsquare_size_m: 0.02\n", "dartboard"),
    ("missing-marker", CHARUCO + "square_size_m: 0.03\n", "needs marker_size_m"),
    ("missing-circle", "type: circles\nsquare_size_m: 0.03\n", "needs circle_diameter_m"),
    ("missing-separation", "type: aruco-grid\nmarker_size_m: 0.03\n", "needs marker_separation_m"),
    ("mm-as-metres", CHARUCO + "square_size_m: 36\nmarker_size_m: 18\n", "did you give millimetres"),
    ("mm-as-metres-grid", "type: apriltag-grid\nmarker_size_m: 30\nmarker_separation_m: 0.006\n", "millimetres"),
    ("marker-not-smaller", CHARUCO + "square_size_m: 0.03\nmarker_size_m: 0.03\n", "must be smaller"),
    ("marker-larger", CHARUCO + "square_size_m: 0.03\nmarker_size_m: 0.04\n", "must be smaller"),
    ("dictionary-too-small", "type: charuco\ncolumns: 11\nrows: 11\nsquare_size_m: 0.02\nmarker_size_m: 0.015\n"
     "dictionary: DICT_4X4_50\n", "use a larger dictionary"),
    ("grid-dictionary-too-small", "type: aruco-grid\ncolumns: 8\nrows: 8\nmarker_size_m: 0.02\n"
     "marker_separation_m: 0.005\ndictionary: DICT_4X4_50\n", "has 50 markers but the board needs 64"),
    ("no-such-dictionary", CHARUCO + "square_size_m: 0.03\nmarker_size_m: 0.02\ndictionary: DICT_9X9_1\n",
     "not an OpenCV ArUco dictionary"),
    ("unknown-key", CHARUCO + "square_size_m: 0.03\nmarker_size_m: 0.02\ncolour: red\n", "unknown field(s) colour"),
    ("mm-key", "type: chessboard\nsquare_size_mm: 36\n", "lengths are given in metres"),
    ("negative-size", "type: chessboard\nsquare_size_m: -0.02\n", "positive length"),
    ("text-size", "type: chessboard\nsquare_size_m: big\n", "positive length"),
    ("one-column", "type: chessboard\ncolumns: 1\nsquare_size_m: 0.02\n", "columns = 1"),
    ("bool-rows", "type: chessboard\nrows: true\nsquare_size_m: 0.02\n", "rows = True"),
    ("tiny-chessboard", "type: chessboard\ncolumns: 2\nrows: 5\nsquare_size_m: 0.02\n", "at least 3x3"),
    ("bad-origin", "type: chessboard\nsquare_size_m: 0.02\norigin: middle\n", "origin 'middle'"),
    ("negative-margin", "type: chessboard\nsquare_size_m: 0.02\nmargin_m: -0.01\n", "margin_m"),
    ("text-margin", "type: chessboard\nsquare_size_m: 0.02\nmargin_m: big\n", "margin_m = 'big' must be >= 0"),
    ("text-legacy", CHARUCO + "square_size_m: 0.03\nmarker_size_m: 0.02\nlegacy_pattern: maybe\n",
     "legacy_pattern = 'maybe' must be true or false"),
    ("number-dictionary", CHARUCO + "square_size_m: 0.03\nmarker_size_m: 0.02\ndictionary: 5\n",
     "dictionary = 5 must be a cv2.aruco DICT_* name"),
    ("number-name", "type: chessboard\nsquare_size_m: 0.02\nname: 7\n", "name = 7 must be text"),
    ("touching-circles", "type: circles\nsquare_size_m: 0.02\ncircle_diameter_m: 0.02\n", "would touch"),
    ("not-a-mapping", "- type: charuco\n", "expected a mapping"),
    ("not-yaml", "type: charuco\ncolumns: [5\n", "not valid YAML"),
    ("empty", "", "is empty"),
    ("only-comments", "# nothing here\n", "is empty"),
]


@pytest.mark.parametrize("text,says", [b[1:] for b in BAD_SPECS], ids=[b[0] for b in BAD_SPECS])
def test_bad_spec_files_are_one_line_errors_naming_the_file(tmp_path, text, says):
    path = tmp_path / "spec.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(BadInputFileError) as caught:
        TargetSpec.load(path)
    message = str(caught.value)
    assert "\n" not in message and says in message and str(path) in message
    assert caught.value.exit_code == 2


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(BadInputFileError, match="target spec not found"):
        TargetSpec.load(tmp_path / "nope.yaml")
    with pytest.raises(BadInputFileError, match="cannot read"):
        TargetSpec.load(tmp_path)  # a directory
    with pytest.raises(BadInputFileError, match="not found"):
        load_target(str(tmp_path / "nope.yaml"))


def test_bad_values_in_python_are_bad_input_errors():
    with pytest.raises(BadInputError, match="more than a metre"):
        TargetSpec(type="chessboard", square_size_m=24.0)
    with pytest.raises(BadInputError, match="must be smaller"):
        TargetSpec(type="charuco", square_size_m=0.02, marker_size_m=0.025)
    with pytest.raises(BadInputFileError, match="unexpected keyword|unknown field"):
        TargetSpec.from_dict({"type": "chessboard", "squares": 3})
    with pytest.raises(BadInputFileError, match="expected a mapping"):
        TargetSpec.from_dict([1, 2])
