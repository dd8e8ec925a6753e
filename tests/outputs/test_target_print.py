"""hecal.outputs.printing and ``hecal target``: exact-scale SVG and PDF, the page layout, previews, the CLI.

The SVG is read back with xml.etree and every shape is checked at its millimetre position; the
shapes are rasterised and compared with OpenCV's own ``generateImage`` pixel for pixel; the PDF and
the SVG are rasterised with PyMuPDF (when installed) and the board is found in the raster by plain
OpenCV, with its corner spacing equal to the square size at the raster's dpi.
"""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pypdfium2 as pdfium
import pytest
import yaml
from typer.testing import CliRunner

from hecal.cli import app
from hecal.cli.target import NEW_DEFAULTS, new_defaults, new_spec, run_target_new, run_target_show
from hecal.errors import BadInputError, BadInputFileError
from hecal.outputs.printing import (
    INFO_HEIGHT_MM,
    PAGE_MARGIN_MM,
    PAGE_SIZES_MM,
    page_layout,
    parse_page,
    preview_png,
    print_target,
    svg_text,
    write_pdf,
    write_svg,
)
from hecal.vision.drawing import feature_positions_mm, marker_cells, target_shapes, texture_image
from hecal.vision.targets import TARGET_TYPES, TargetSpec

SVG = "{http://www.w3.org/2000/svg}"
PLAIN_ENV = {"FORCE_COLOR": None, "TTY_COMPATIBLE": None, "TTY_INTERACTIVE": None}

CHARUCO = TargetSpec(type="charuco", columns=5, rows=7, square_size_m=0.032, marker_size_m=0.024, name="ch")
LEGACY = TargetSpec(type="charuco", columns=5, rows=6, square_size_m=0.032, marker_size_m=0.024, legacy_pattern=True)
CHESS = TargetSpec(type="chessboard", columns=7, rows=10, square_size_m=0.024)
ASYM = TargetSpec(type="asymmetric-circles", columns=4, rows=11, square_size_m=0.04, circle_diameter_m=0.015)
CIRCLES = TargetSpec(type="circles", columns=6, rows=8, square_size_m=0.025, circle_diameter_m=0.0125)
ARUCO = TargetSpec(type="aruco-grid", columns=4, rows=5, marker_size_m=0.024, marker_separation_m=0.006)
APRIL = TargetSpec(type="apriltag-grid", columns=4, rows=5, marker_size_m=0.032, marker_separation_m=0.008)


def cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args], env=PLAIN_ENV)


def assert_one_line_error(result, code=2, says=()):
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert result.exit_code == code, result.output
    assert len(lines) == 1 and lines[0].startswith("error: "), result.output
    assert "Traceback" not in result.output and result.stdout == ""
    for text in [says] if isinstance(says, str) else says:
        assert text in lines[0], lines[0]
    return lines[0]


def svg_root(spec, page="auto"):
    text, layout = svg_text(spec, page)
    return ET.fromstring(text), layout


def rects(root, cls):
    return [{k: float(e.get(k)) for k in ("x", "y", "width", "height")}
            for e in root.iter(f"{SVG}rect") if e.get("class") == cls]


def path_rects(d: str) -> list[tuple[float, float, float, float]]:
    """The rectangles of a marker path written as ``M x y h w v h h -w z`` runs."""
    out = []
    for x, y, w, h, w2 in re.findall(r"M(\S+) (\S+?)h(\S+?)v(\S+?)h(\S+?)z", d):
        assert float(w2) == -float(w)
        out.append((float(x), float(y), float(w), float(h)))
    return out


# ------------------------------------------------------------------------------------------ the SVG
@pytest.mark.parametrize("page,size", [("A4", (210, 297)), ("Letter", (215.9, 279.4)), ("A3", (297, 420)),
                                       ("400x500", (400, 500)), ("auto", (210, 297))])
def test_svg_is_mm_at_the_page_size(page, size):
    root, layout = svg_root(CHARUCO, page)
    assert root.tag == f"{SVG}svg"
    w, h = size
    assert root.get("width") == f"{w:g}mm" and root.get("height") == f"{h:g}mm"
    assert [float(v) for v in root.get("viewBox").split()] == [0, 0, w, h]
    assert (layout.width_mm, layout.height_mm) == (w, h)


def test_landscape_when_only_landscape_fits():
    wide = TargetSpec(type="chessboard", columns=10, rows=7, square_size_m=0.024)
    root, layout = svg_root(wide, "A4")
    assert layout.orientation == "landscape"
    assert (root.get("width"), root.get("height")) == ("297mm", "210mm")


def test_scale_bar_is_exactly_100_mm():
    root, layout = svg_root(CHARUCO)
    (bar,) = [e for e in root.iter(f"{SVG}rect") if e.get("id") == "scale-bar"]
    x, y, w = float(bar.get("x")), float(bar.get("y")), float(bar.get("width"))
    assert w == 100.0
    ticks = rects(root, "tick")
    assert len(ticks) == 11
    assert min(t["x"] for t in ticks) == x and max(t["x"] + t["width"] for t in ticks) == pytest.approx(x + 100)
    pattern_bottom = layout.pattern_y_mm + CHARUCO.pattern_size_m[1] * 1e3
    assert y > pattern_bottom and y + 3 <= layout.height_mm - PAGE_MARGIN_MM
    assert PAGE_MARGIN_MM <= x and x + 100 <= layout.width_mm - PAGE_MARGIN_MM
    words = " ".join(t.text for t in root.iter(f"{SVG}text"))
    assert "it must be 100 mm" in words and CHARUCO.describe() in words and "print at 100 %" in words


def test_spec_text_in_the_margin_and_the_yaml_in_desc():
    root, layout = svg_root(CHARUCO)
    texts = list(root.iter(f"{SVG}text"))
    assert len(texts) == 3
    for t in texts:
        assert float(t.get("y")) > layout.pattern_y_mm + CHARUCO.pattern_size_m[1] * 1e3
        assert float(t.get("y")) < layout.height_mm - PAGE_MARGIN_MM + 0.01
    assert yaml.safe_load(root.find(f"{SVG}desc").text) == CHARUCO.to_dict()
    assert "160.00 x 224.00 mm" in texts[1].text and "24 inner corners" in texts[1].text


def test_chessboard_squares_at_exact_mm_positions():
    root, layout = svg_root(CHESS)
    s = 24.0
    got = {(r["x"], r["y"], r["width"], r["height"]) for r in rects(root, "square")}
    expected = {(round(layout.pattern_x_mm + i * s, 4), round(layout.pattern_y_mm + j * s, 4), s, s)
                for j in range(CHESS.rows) for i in range(CHESS.columns) if (i + j) % 2 == 0}
    assert got == expected
    # the first inner corner (the origin) is the bottom-right corner of the black square (0, 0)
    first = feature_positions_mm(CHESS, layout)[0]
    assert np.allclose(first, [layout.pattern_x_mm + s, layout.pattern_y_mm + s])


@pytest.mark.parametrize("spec", [CHARUCO, LEGACY], ids=["charuco", "legacy"])
def test_charuco_squares_and_markers_follow_opencvs_board(spec):
    root, layout = svg_root(spec)
    ox, oy = layout.pattern_x_mm, layout.pattern_y_mm
    s = spec.square_size_m * 1e3
    squares = {(round((r["x"] - ox) / s), round((r["y"] - oy) / s)) for r in rects(root, "square")}
    shifted = spec.legacy_pattern and spec.rows % 2 == 0
    assert squares == {(i, j) for j in range(spec.rows) for i in range(spec.columns) if (i + j + shifted) % 2 == 0}
    paths = [e for e in root.iter(f"{SVG}path") if e.get("class") == "marker"]
    ids = np.asarray(spec.board.getIds()).ravel()
    assert [int(p.get("data-id")) for p in paths] == ids.tolist()
    for path, marker_id, corners in zip(paths, ids, spec.board.getObjPoints()):
        corner0 = np.asarray(corners).reshape(-1, 3)[0, :2] * 1e3 + [ox, oy]
        square = tuple(int(v) for v in np.floor((corner0 - [ox, oy]) / s))
        assert square not in squares  # markers only in white squares
        assert_marker_path(spec, path.get("d"), marker_id, corner0)


def assert_marker_path(spec, d, marker_id, corner0):
    """The path's runs are exactly the marker's black cells, placed from ``corner0`` (mm)."""
    bits = marker_cells(spec, marker_id)
    n = bits.shape[0]
    cell = spec.marker_size_m * 1e3 / n
    drawn = np.zeros_like(bits)
    for x, y, w, h in path_rects(d):
        u0, v0 = (x - corner0[0]) / cell, (y - corner0[1]) / cell
        u1, v1 = u0 + w / cell, v0 + h / cell
        for value in (u0, v0, u1, v1):
            assert abs(value - round(value)) < 1e-3  # on the cell grid, to 1/1000 of a cell
        assert round(v1 - v0) == 1
        drawn[round(v0):round(v1), round(u0):round(u1)] = True
    assert np.array_equal(drawn, bits)
    assert bits[0].all() and bits[-1].all() and bits[:, 0].all() and bits[:, -1].all()  # the black border


@pytest.mark.parametrize("spec", [ARUCO, APRIL], ids=["aruco", "apriltag"])
def test_grid_markers_at_their_object_points(spec):
    root, layout = svg_root(spec)
    paths = [e for e in root.iter(f"{SVG}path") if e.get("class") == "marker"]
    assert len(paths) == spec.columns * spec.rows and not rects(root, "square")
    outer = feature_positions_mm(spec, layout).reshape(-1, 4, 2)
    for path in paths:
        marker_id = int(path.get("data-id"))
        assert_marker_path(spec, path.get("d"), marker_id, outer[marker_id, 0])


@pytest.mark.parametrize("spec", [CIRCLES, ASYM], ids=["circles", "asymmetric"])
def test_circles_at_the_object_points(spec):
    root, layout = svg_root(spec)
    circles = [(float(e.get("cx")), float(e.get("cy")), float(e.get("r"))) for e in root.iter(f"{SVG}circle")]
    assert len(circles) == spec.feature_count
    assert np.allclose([c[:2] for c in circles], feature_positions_mm(spec, layout), atol=1e-4)
    assert all(c[2] == spec.circle_diameter_m / 2 * 1e3 for c in circles)


def test_origin_center_moves_the_frame_not_the_print():
    centred = TargetSpec(**{**CHARUCO.to_dict(), "origin": "center"})
    a, _ = svg_text(CHARUCO)
    b, layout = svg_text(centred)
    strip = re.compile(r"<title>.*</title>|<desc>.*</desc>|<text.*</text>", re.S)
    assert strip.sub("", a) == strip.sub("", b)
    assert np.allclose(feature_positions_mm(centred, layout), feature_positions_mm(CHARUCO, layout))


def raster_of_shapes(shapes, px_per_mm: int) -> np.ndarray:
    """The shapes filled at whole-pixel coordinates (every edge falls on a pixel edge here)."""
    image = np.full((round(shapes.height_mm * px_per_mm), round(shapes.width_mm * px_per_mm)), 255, np.uint8)
    for r in [*shapes.squares, *(c for m in shapes.markers for c in m.cells)]:
        x0, y0, x1, y1 = (v * px_per_mm for v in (r.x_mm, r.y_mm, r.x_mm + r.w_mm, r.y_mm + r.h_mm))
        for v in (x0, y0, x1, y1):
            assert abs(v - round(v)) < 1e-3
        image[round(y0):round(y1), round(x0):round(x1)] = 0
    return image


@pytest.mark.parametrize("spec,px_per_mm", [(CHARUCO, 2), (LEGACY, 2), (LEGACY, 3), (ARUCO, 2), (APRIL, 2)],
                         ids=["charuco", "legacy", "legacy-3", "aruco", "apriltag"])
def test_vector_shapes_equal_opencvs_generate_image(spec, px_per_mm):
    mine = raster_of_shapes(target_shapes(spec), px_per_mm)
    h, w = mine.shape
    theirs = spec.board.generateImage((w, h), marginSize=0, borderBits=1)
    assert np.array_equal(mine, theirs)


# ------------------------------------------------------------------------------------------ the page
def test_auto_page_choice():
    assert page_layout(CHARUCO).label == "A4 portrait (210 x 297 mm)"
    medium = TargetSpec(type="charuco", columns=6, rows=8, square_size_m=0.04, marker_size_m=0.03)
    assert page_layout(medium).name == "A3"
    huge = TargetSpec(type="charuco", columns=12, rows=9, square_size_m=0.06, marker_size_m=0.045)
    layout = page_layout(huge)
    assert layout.name == "custom"
    assert layout.width_mm >= 720 + 2 * PAGE_MARGIN_MM and layout.height_mm >= 540 + INFO_HEIGHT_MM
    assert any("does not fit on A3" in w for w in layout.warnings)


@pytest.mark.parametrize("page", ["A4", "Letter", "300x300"])
def test_a_page_that_is_too_small_is_one_line_error(page):
    medium = TargetSpec(type="charuco", columns=6, rows=8, square_size_m=0.04, marker_size_m=0.03)
    with pytest.raises(BadInputError, match="does not fit on") as caught:
        page_layout(medium, page)
    assert "\n" not in str(caught.value) and "240.0 x 320.0 mm" in str(caught.value)


def test_page_names():
    assert parse_page("a4") == ("A4", PAGE_SIZES_MM["A4"])
    assert parse_page(" LETTER ") == ("Letter", PAGE_SIZES_MM["Letter"])
    assert parse_page("600x800mm") == ("custom", (600.0, 800.0))
    assert parse_page("Auto") == ("auto", None)
    for bad in ("A5", "600", "0x100", "x", ""):
        with pytest.raises(BadInputError, match="use A4, Letter, A3, auto"):
            parse_page(bad)


def test_a_page_larger_than_a_pdf_reader_opens_is_refused_before_anything_is_written(tmp_path):
    spec = tmp_path / "spec.yaml"
    assert cli("target", "new", "charuco", "-o", spec).exit_code == 0
    out = tmp_path / "t.pdf"
    for page in ("100000000x100000000", "600x5081", "5081x600"):
        line = assert_one_line_error(cli("target", "print", spec, "-o", out, "--page", page), 2,
                                     says="at most 5080 mm a side")
        assert line.startswith(f"error: page '{page}' is ")
        assert not out.exists()
    assert parse_page("5080x5080") == ("custom", (5080.0, 5080.0))


def test_thin_white_border_is_a_warning():
    tight = TargetSpec(type="chessboard", columns=7, rows=10, square_size_m=0.024, margin_m=0.02)
    layout = page_layout(tight, "A4")
    assert any("of white around the pattern" in w for w in layout.warnings)
    assert page_layout(CHARUCO).warnings == ()


def test_text_shrinks_to_fit_a_narrow_page():
    small = TargetSpec(type="chessboard", columns=4, rows=3, square_size_m=0.02)
    root, layout = svg_root(small, "120x200")
    from reportlab.pdfbase.pdfmetrics import stringWidth

    for t in root.iter(f"{SVG}text"):
        font = "Helvetica-Bold" if t.get("font-weight") == "bold" else "Helvetica"
        end = float(t.get("x")) + stringWidth(t.text, font, float(t.get("font-size")))
        assert end <= layout.width_mm - PAGE_MARGIN_MM + 0.01


# ------------------------------------------------------------------------------------------ PDF and rasters
def test_pdf_page_and_metadata(tmp_path):
    printed = write_pdf(CHARUCO, tmp_path / "t.pdf", "Letter")
    data = printed.path.read_bytes()
    assert data.startswith(b"%PDF-") and b"/PrintScaling /None" in data
    box = re.search(rb"/MediaBox \[\s*0 0 ([\d.]+) ([\d.]+)\s*\]", data)
    assert box and float(box.group(1)) == pytest.approx(215.9 * 72 / 25.4, abs=0.01)
    assert float(box.group(2)) == pytest.approx(279.4 * 72 / 25.4, abs=0.01)
    assert write_pdf(CHARUCO, tmp_path / "u.pdf", "Letter").path.read_bytes() == data  # reproducible


def _raster(path, dpi):
    """Grey raster of the first page of a PDF at ``dpi`` (pypdfium2), and the page width (pt)."""
    pdf = pdfium.PdfDocument(str(path))
    page = pdf[0]
    image = page.render(scale=dpi / 72, grayscale=True).to_numpy()
    return (image if image.ndim == 2 else image[:, :, 0]).copy(), page.get_width()


def _printed_pdf(spec, path, page="auto"):
    """The PDF of ``spec``; for an .svg name, the SVG is written too and must share the PDF's layout."""
    if path.suffix == ".svg":
        svg = print_target(spec, path, page)
        pdf = print_target(spec, path.with_suffix(".pdf"), page)
        assert svg.layout == pdf.layout
        return pdf
    return print_target(spec, path, page)


@pytest.mark.parametrize("suffix", [".pdf", ".svg"])
def test_raster_chessboard_has_the_square_size_at_the_dpi(tmp_path, suffix):
    dpi = 150
    printed = _printed_pdf(CHESS, tmp_path / f"chess{suffix}", "A4")
    image, width_pt = _raster(printed.path, dpi)
    assert width_pt == pytest.approx(210 * 72 / 25.4, abs=0.01)
    assert np.allclose(image.shape, (297 / 25.4 * dpi, 210 / 25.4 * dpi), atol=1)
    found, corners = cv2.findChessboardCornersSB(image, (CHESS.columns - 1, CHESS.rows - 1))
    assert found
    grid = corners.reshape(CHESS.rows - 1, CHESS.columns - 1, 2)
    step = 24.0 / 25.4 * dpi
    along_x = np.linalg.norm(np.diff(grid, axis=1), axis=2).mean()
    along_y = np.linalg.norm(np.diff(grid, axis=0), axis=2).mean()
    assert along_x == pytest.approx(step, rel=0.01) and along_y == pytest.approx(step, rel=0.01)
    # and every corner where the layout put it (SB numbers this board from the other end, see test_targets)
    expected = feature_positions_mm(CHESS, printed.layout) / 25.4 * dpi - 0.5
    assert np.abs(corners.reshape(-1, 2)[::-1] - expected).max() < 1.0
    # the scale bar's dark run along its middle is 100 mm at this dpi (within a pixel each end)
    bar = printed.layout.scale_bar
    row = image[int(round((bar.y_mm + bar.h_mm / 2) / 25.4 * dpi))]
    dark = np.flatnonzero(row < 128)
    start = int(round(bar.x_mm / 25.4 * dpi))
    run = dark[(dark >= start - 2) & (dark <= start + 100 / 25.4 * dpi + 2)]
    assert (run.max() - run.min() + 1) == pytest.approx(100 / 25.4 * dpi, abs=2)


@pytest.mark.parametrize("spec,suffix", [(CHARUCO, ".pdf"), (LEGACY, ".svg"), (APRIL, ".pdf"), (ASYM, ".svg")],
                         ids=["charuco-pdf", "legacy-svg", "apriltag-pdf", "asymmetric-svg"])
def test_raster_is_found_by_opencv_where_the_layout_says(tmp_path, spec, suffix):
    dpi = 120
    printed = _printed_pdf(spec, tmp_path / f"t{suffix}")
    image, _ = _raster(printed.path, dpi)
    expected = feature_positions_mm(spec, printed.layout) / 25.4 * dpi - 0.5
    if spec.type == "charuco":
        corners, ids, _, _ = cv2.aruco.CharucoDetector(spec.board).detectBoard(image)
        ids, found = ids.ravel(), corners.reshape(-1, 2)
    elif spec.type == "asymmetric-circles":
        ok, centres = cv2.findCirclesGrid(image, (spec.columns, spec.rows), flags=cv2.CALIB_CB_ASYMMETRIC_GRID)
        assert ok
        ids, found = np.arange(spec.feature_count), centres.reshape(-1, 2)
    else:
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        corners, marker_ids, _ = cv2.aruco.ArucoDetector(spec.aruco_dictionary, params).detectMarkers(image)
        ids = (4 * marker_ids.reshape(-1, 1) + np.arange(4)).ravel()
        found = np.concatenate([c.reshape(4, 2) for c in corners])
    assert sorted(ids.tolist()) == list(range(spec.feature_count))
    assert np.abs(found - expected[ids]).max() < 1.0


# ------------------------------------------------------------------------------------------ files
def test_print_target_by_suffix(tmp_path):
    assert print_target(CHESS, tmp_path / "a.SVG").path.read_text().startswith("<?xml")
    assert print_target(CHESS, tmp_path / "a.pdf").path.read_bytes().startswith(b"%PDF")
    with pytest.raises(BadInputError, match="name the output .svg or .pdf"):
        print_target(CHESS, tmp_path / "a.png")
    with pytest.raises(BadInputFileError, match="cannot write it"):
        write_svg(CHESS, tmp_path / "no" / "such" / "dir.svg")
    with pytest.raises(BadInputFileError, match="cannot write it"):
        write_pdf(CHESS, tmp_path / "no" / "such" / "dir.pdf")


def test_preview_png_is_the_texture(tmp_path):
    path = preview_png(CHARUCO, tmp_path / "p.png", pixels_per_mm=2)
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    assert np.array_equal(image, texture_image(CHARUCO, 2000)[0])
    with pytest.raises(BadInputFileError, match="cannot write the preview"):
        preview_png(CHARUCO, tmp_path / "missing" / "p.png")
    with pytest.raises(BadInputError, match="positive"):
        preview_png(CHARUCO, tmp_path / "p.png", pixels_per_mm=0)


# ------------------------------------------------------------------------------------------ CLI
@pytest.mark.parametrize("kind", TARGET_TYPES)
def test_new_writes_a_valid_editable_spec_that_fits_a4_and_letter(tmp_path, kind):
    path = tmp_path / f"{kind}.yaml"
    result = cli("target", "new", kind, "-o", path)
    assert result.exit_code == 0, result.output
    spec = TargetSpec.load(path)
    assert spec == new_spec(kind) and spec.type == kind
    text = path.read_text()
    assert "metres" in text and "# " in text
    assert "_mm" not in "".join(line.split("#")[0] for line in text.splitlines())
    defaults = new_defaults(kind)
    size_mm = defaults.get("square_mm", defaults.get("marker_mm")) / 1e3
    assert size_mm in (spec.square_size_m, spec.marker_size_m)
    if kind == "charuco":  # the simulated cell's board: 240 x 180 mm, on A3
        assert page_layout(spec, "auto").label.startswith("A3")
        return
    assert NEW_DEFAULTS[kind] == defaults
    for page in ("A4", "Letter"):
        page_layout(spec, page)


def test_new_charuco_is_the_board_of_the_default_world_and_the_simulated_camera(tmp_path):
    from hecal.cell.world import load_world
    from hecal.fakes.cell import SimulatedCamera, get_cell

    path = tmp_path / "board.yaml"
    assert cli("target", "new", "charuco", "-o", path).exit_code == 0
    printed = TargetSpec.load(path)
    assert printed == load_world().target
    assert SimulatedCamera(get_cell()).world.target == printed
    # sizes given: the rest of the world's board stays (its dictionary, origin), the marker follows
    smaller = new_spec("charuco", square_mm=25)
    assert (smaller.dictionary, smaller.origin, smaller.columns, smaller.rows) == ("DICT_5X5_100", "center", 8, 6)
    assert smaller.marker_size_m == pytest.approx(0.01875)
    page_layout(smaller, "A4")


def test_new_takes_millimetres_and_writes_metres(tmp_path):
    path = tmp_path / "board.yaml"
    spec = run_target_new("charuco", path, columns=8, rows=11, square_mm=36.195, marker_mm=18.256,
                          origin="center", margin_mm=5, legacy_pattern=True, dictionary="DICT_5X5_100")
    data = yaml.safe_load(path.read_text())
    assert data["square_size_m"] == 0.036195 and data["marker_size_m"] == 0.018256 and data["margin_m"] == 0.005
    assert spec.legacy_pattern and spec.origin == "center" and spec.dictionary == "DICT_5X5_100"
    assert new_spec("charuco", square_mm=40).marker_size_m == 0.03  # the marker follows the square
    assert new_spec("aruco-grid", marker_mm=30).marker_separation_m == 0.006


@pytest.mark.parametrize("args,says", [
    (["charuco", "--square-mm", "0.03"], "less than a millimetre"),
    (["charuco", "--square-mm", "20", "--marker-mm", "25"], "--marker-mm 25 must be smaller than --square-mm 20"),
    (["chessboard", "--marker-mm", "20"], "--marker-mm does not apply to a chessboard"),
    (["circles", "--dictionary", "DICT_4X4_50"], "--dictionary does not apply"),
    (["aruco-grid", "--legacy-pattern"], "charuco targets only"),
    (["charuco", "--columns", "12", "--rows", "12", "--dictionary", "DICT_4X4_50"], "use a larger dictionary"),
    (["aruco-grid", "--dictionary", "DICT_NOPE"], "not an OpenCV ArUco dictionary"),
    (["chessboard", "--columns", "1"], "columns = 1"),
    (["chessboard", "--margin-mm", "-1"], ">= 0"),
])
def test_new_refuses_bad_sizes_in_one_line(tmp_path, args, says):
    path = tmp_path / "spec.yaml"
    assert_one_line_error(cli("target", "new", *args, "-o", path), 2, says)
    assert not path.exists()


def test_new_does_not_overwrite_without_force(tmp_path):
    path = tmp_path / "spec.yaml"
    path.write_text("keep me")
    assert_one_line_error(cli("target", "new", "chessboard", "-o", path), 2, "--force")
    assert path.read_text() == "keep me"
    assert cli("target", "new", "chessboard", "-o", path, "--force").exit_code == 0
    assert TargetSpec.load(path).type == "chessboard"
    assert cli("target", "new", "dartboard", "-o", tmp_path / "x.yaml").exit_code == 2  # typer's choice check


def test_show_prints_what_it_is(tmp_path):
    spec_path = CHARUCO.save(tmp_path / "bench.yaml")
    result = cli("target", "show", spec_path)
    assert result.exit_code == 0, result.output
    out = result.stdout
    assert CHARUCO.describe() in out and "160.00 x 224.00 mm" in out and "features: 24" in out
    assert "A4 portrait" in out and result.stderr == ""
    preview = tmp_path / "p.png"
    result = cli("target", "show", spec_path, "-o", preview, "--pixels-per-mm", "2")
    assert result.exit_code == 0 and cv2.imread(str(preview)).shape[:2] == (488, 360)
    data = json.loads(cli("target", "show", spec_path, "--json").stdout)
    assert data["feature_count"] == 24 and data["pattern_width_mm"] == 160 and data["name"] == "bench"


def test_show_warns_about_a_pattern_that_looks_the_same_turned_around(tmp_path):
    spec_path = TargetSpec(type="chessboard", columns=8, rows=6, square_size_m=0.02).save(tmp_path / "even.yaml")
    result = cli("target", "show", spec_path)
    assert result.exit_code == 0 and result.stderr.startswith("warning: ") and "180 degrees" in result.stderr
    assert run_target_show(CHESS)["warning"] is None


@pytest.mark.parametrize("suffix", ["svg", "pdf"])
def test_print_command(tmp_path, suffix):
    spec_path = CHARUCO.save(tmp_path / "bench.yaml")
    out = tmp_path / f"bench.{suffix}"
    result = cli("target", "print", spec_path, "-o", out, "--page", "Letter")
    assert result.exit_code == 0, result.output
    assert out.exists() and "Letter portrait" in result.stdout and "100 mm" in result.stdout
    assert result.stderr == ""


def test_print_command_warns_for_a_custom_page(tmp_path):
    huge = TargetSpec(type="chessboard", columns=9, rows=12, square_size_m=0.05)
    result = cli("target", "print", huge.save(tmp_path / "huge.yaml"), "-o", tmp_path / "huge.svg")
    assert result.exit_code == 0 and "does not fit on A3" in result.stderr
    root = ET.parse(tmp_path / "huge.svg").getroot()
    assert root.get("width") == f"{page_layout(huge).width_mm:g}mm"


@pytest.mark.parametrize("args,says", [
    (["--page", "A4"], "does not fit on A4"),
    (["--page", "A5"], "page 'A5' is unknown"),
    (["--page", "auto", "--output-suffix", "png"], "name the output .svg or .pdf"),
])
def test_print_command_errors_are_one_line(tmp_path, args, says):
    spec_path = TargetSpec(type="chessboard", columns=9, rows=12, square_size_m=0.03).save(tmp_path / "s.yaml")
    out = tmp_path / "t.pdf"
    if "--output-suffix" in args:
        args, out = args[:2], tmp_path / "t.png"
    assert_one_line_error(cli("target", "print", spec_path, "-o", out, *args), 2, says)
    assert not out.exists()


def test_print_and_show_of_a_bad_spec_are_one_line_errors(tmp_path):
    missing = tmp_path / "nope.yaml"
    assert_one_line_error(cli("target", "show", missing), 2, "target spec not found")
    assert_one_line_error(cli("target", "print", missing, "-o", tmp_path / "t.svg"), 2, "target spec not found")
    bad = tmp_path / "bad.yaml"
    bad.write_text("type: charuco\nsquare_size_m: 30\nmarker_size_m: 20\n")
    assert_one_line_error(cli("target", "print", bad, "-o", tmp_path / "t.svg"), 2, "did you give millimetres")
    assert_one_line_error(cli("target", "print", CHESS.save(tmp_path / "c.yaml"), "-o",
                              tmp_path / "no" / "t.svg"), 2, "cannot write it")
