"""Printable calibration targets at exact physical scale: SVG and PDF pages, PNG previews.

The geometry comes first and is shared by both writers. :func:`target_shapes` turns a
:class:`~hecal.vision.targets.TargetSpec` into vector shapes in millimetres in the *pattern frame*: x to
the right along the columns, y down along the rows, origin at the pattern's top-left corner, which
is OpenCV's board frame shifted by ``pattern_bounds_opencv()[0]`` (so a printed point at pattern
``(x_mm, y_mm)`` is the OpenCV board point ``lo + (x_mm, y_mm) / 1000``). The page seen from the
front is then the board seen from the camera's side: x right, y down, z into the paper.

- squares (charuco, chessboard): one black rectangle each; a charuco board's black squares are
  the squares that hold no marker in ``board.getObjPoints()``, so ``legacy_pattern`` and the
  OpenCV version's layout are followed exactly;
- markers (charuco, ArUco and AprilTag grids): the marker's cells from the dictionary
  (``Dictionary.generateImageMarker(id, bits + 2)`` at one pixel per cell, border included),
  placed on the marker's four corners from ``getObjPoints()``; the black cells of a row are merged
  into runs and each marker is one filled path (no hairline seams between abutting cells);
- circles (circle grids): one filled circle per feature, ``circle_diameter_m`` across.

:func:`page_layout` puts the pattern on a page (A4, Letter, A3 or ``WIDTHxHEIGHT`` in mm; ``auto``
takes the first of A4, Letter, A3 in either orientation that fits, else a custom page just big
enough) with an information block under it: the spec in words and a 100 mm scale bar to measure
after printing. :func:`write_svg` (mm units: ``width="210mm"`` and a viewBox in mm, every shape a
vector element) and :func:`write_pdf` (reportlab, points = mm * 72 / 25.4, print scaling off) draw
the same layout; :func:`print_target` picks one by the file's suffix. :func:`preview_png` writes
:meth:`TargetSpec.texture` as a quick raster look.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from xml.sax.saxutils import escape

import cv2
import numpy as np
import yaml
from reportlab.pdfbase.pdfmetrics import stringWidth
from reportlab.pdfgen.canvas import FILL_NON_ZERO, Canvas

from hecal.errors import BadInputError, BadInputFileError
from hecal.vision.drawing import Rect, target_shapes, texture_image
from hecal.vision.frames import FEATURE_WORDS
from hecal.vision.targets import TargetSpec, load_target

#: Paper sizes (width, height) in mm, portrait.
PAGE_SIZES_MM = {"A4": (210.0, 297.0), "Letter": (215.9, 279.4), "A3": (297.0, 420.0)}
#: ``auto`` tries these, each portrait then landscape, before a custom page.
AUTO_PAGES = ("A4", "Letter", "A3")
#: Nothing is drawn closer than this to the paper's edge (printers cannot print there).
PAGE_MARGIN_MM = 10.0
#: The information block under the pattern: title, details, scale-bar label and the bar.
INFO_HEIGHT_MM = 15.0
#: Least white space between the pattern and the information block.
MIN_GAP_MM = 3.0
SCALE_BAR_MM = 100.0
#: The most pixels a PNG preview may have (its float32 coverage buffer is 4 bytes a pixel).
MAX_PREVIEW_PIXELS = 64e6
PT_PER_MM = 72.0 / 25.4
#: The longest page side (mm): 14400 pt (200 in), the largest page PDF readers open, and room for
#: the largest pattern a spec may hold (5 m) with its margins and scale bar.
MAX_PAGE_SIDE_MM = 200 * 25.4
FONT = "Helvetica"

_SVG_NS = "http://www.w3.org/2000/svg"


# ---------------------------------------------------------------------------------------- geometry


# ---------------------------------------------------------------------------------------- the page
@dataclass(frozen=True)
class PageLayout:
    """Where everything goes on the page (mm from the page's top-left corner, y down)."""

    name: str  # "A4", "Letter", "A3" or "custom"
    orientation: str  # "portrait" or "landscape"
    width_mm: float
    height_mm: float
    pattern_x_mm: float  # the pattern frame's origin on the page
    pattern_y_mm: float
    info_x_mm: float  # top-left of the information block
    info_y_mm: float
    warnings: tuple[str, ...] = ()

    @property
    def scale_bar(self) -> Rect:
        """The 100 mm scale bar on the page."""
        return Rect(self.info_x_mm, self.info_y_mm + 11.6, SCALE_BAR_MM, 1.2)

    @property
    def label(self) -> str:
        size = f"{self.width_mm:g} x {self.height_mm:g} mm"
        return f"custom {size}" if self.name == "custom" else f"{self.name} {self.orientation} ({size})"


def parse_page(page: str) -> tuple[str, tuple[float, float] | None]:
    """``("auto", None)``, ``("A4", (210, 297))`` or ``("custom", (w, h))`` from a page name."""
    text = str(page).strip()
    if text.lower() == "auto":
        return "auto", None
    for name, size in PAGE_SIZES_MM.items():
        if text.lower() == name.lower():
            return name, size
    match = re.fullmatch(r"(\d+(?:\.\d*)?)\s*[xX*]\s*(\d+(?:\.\d*)?)\s*(?:mm)?", text)
    if match:
        w, h = float(match.group(1)), float(match.group(2))
        if max(w, h) > MAX_PAGE_SIDE_MM:
            raise BadInputError(
                f"page {page!r} is {max(w, h) / 1e3:g} m across: a page is at most {MAX_PAGE_SIDE_MM:g} mm a side "
                "(200 in, the largest a PDF reader opens): give WIDTHxHEIGHT in millimetres, or --page auto"
            )
        if w > 0 and h > 0:
            return "custom", (w, h)
    raise BadInputError(
        f"page {page!r} is unknown: use A4, Letter, A3, auto, or WIDTHxHEIGHT in millimetres (e.g. 600x800)"
    )


def page_layout(spec, page: str = "auto") -> PageLayout:
    """Lay ``spec``'s pattern and its information block out on ``page``.

    Raises :class:`BadInputError` when a named or custom page is too small for the pattern with its
    scale bar; ``auto`` never fails (it falls back to a custom page, with a warning).
    """
    spec = load_target(spec)
    pattern_w, pattern_h = (float(v) * 1e3 for v in spec.pattern_size_m)
    name, size = parse_page(page)

    def fits(w, h):
        usable_w, usable_h = w - 2 * PAGE_MARGIN_MM, h - 2 * PAGE_MARGIN_MM
        return max(pattern_w, SCALE_BAR_MM) <= usable_w + 1e-9 and \
            pattern_h + MIN_GAP_MM + INFO_HEIGHT_MM <= usable_h + 1e-9

    if name == "custom":
        if not fits(*size):
            raise BadInputError(_does_not_fit(spec, pattern_w, pattern_h, f"a {size[0]:g} x {size[1]:g} mm page"))
        return _place(spec, "custom", "portrait" if size[0] <= size[1] else "landscape", *size)
    names = AUTO_PAGES if name == "auto" else (name,)
    for candidate in names:
        w, h = PAGE_SIZES_MM[candidate]
        for orientation, (pw, ph) in (("portrait", (w, h)), ("landscape", (h, w))):
            if fits(pw, ph):
                return _place(spec, candidate, orientation, pw, ph)
    if name != "auto":
        w, h = PAGE_SIZES_MM[name]
        raise BadInputError(_does_not_fit(spec, pattern_w, pattern_h, f"{name} ({w:g} x {h:g} mm, either way round)"))
    margin_mm = spec.margin_m * 1e3
    w = math.ceil(max(pattern_w, SCALE_BAR_MM) + 2 * PAGE_MARGIN_MM)
    h = math.ceil(pattern_h + max(margin_mm, MIN_GAP_MM) + INFO_HEIGHT_MM + 2 * PAGE_MARGIN_MM)
    layout = _place(spec, "custom", "portrait" if w <= h else "landscape", float(w), float(h))
    warning = (f"the target ({pattern_w:.1f} x {pattern_h:.1f} mm) does not fit on A3: this is a custom "
               f"{w} x {h} mm page for a large-format printer (or use smaller squares)")
    return replace(layout, warnings=(warning, *layout.warnings))


def _does_not_fit(spec, pattern_w, pattern_h, where) -> str:
    return (f"the target ({pattern_w:.1f} x {pattern_h:.1f} mm, plus {INFO_HEIGHT_MM + MIN_GAP_MM:g} mm for its "
            f"scale bar and {PAGE_MARGIN_MM:g} mm page margins) does not fit on {where}: use a larger --page, "
            "--page auto, or make the squares smaller in the spec")


def _place(spec, name, orientation, width, height) -> PageLayout:
    pattern_w, pattern_h = (float(v) * 1e3 for v in spec.pattern_size_m)
    margin_mm = spec.margin_m * 1e3
    free_h = height - 2 * PAGE_MARGIN_MM - pattern_h - INFO_HEIGHT_MM
    gap = min(max(margin_mm, MIN_GAP_MM), free_h)
    top = round((height - (pattern_h + gap + INFO_HEIGHT_MM)) / 2, 1)
    left = round((width - pattern_w) / 2, 1)
    info_x = max(PAGE_MARGIN_MM, min(left, width - PAGE_MARGIN_MM - SCALE_BAR_MM))
    white = min(left, top, gap)
    warnings = ()
    if white < margin_mm - 0.05:
        warnings = (f"only {white:.1f} mm of white around the pattern on this page, less than the spec's "
                    f"margin_m ({margin_mm:.1f} mm): keep that border free when mounting the print",)
    return PageLayout(name, orientation, float(width), float(height), left, top, info_x, top + pattern_h + gap,
                      warnings)


# ---------------------------------------------------------------------------------------- words


def origin_words(spec: TargetSpec) -> str:
    """Where the target frame's origin is on the print, in words."""
    if spec.origin == "center":
        return "the pattern's centre"
    if spec.type == "chessboard":
        return "the top-left inner corner"
    if spec.type in ("circles", "asymmetric-circles"):
        return "the top-left circle's centre"
    return "the pattern's top-left corner"


def info_lines(spec: TargetSpec, layout: PageLayout) -> tuple[str, str, str]:
    """The three lines of text under the pattern: what, details, how to check the print."""
    pattern_w, pattern_h = (float(v) * 1e3 for v in spec.pattern_size_m)
    title = "hecal target" + (f" '{spec.name}'" if spec.name else "") + f": {spec.describe()}"
    details = (f"pattern {pattern_w:.2f} x {pattern_h:.2f} mm, {spec.feature_count} {FEATURE_WORDS[spec.type]}; "
               f"origin at {origin_words(spec)}, x right, y down; page {layout.label}")
    check = "print at 100 % (actual size, no fit-to-page), then measure this bar: it must be 100 mm"
    return title, details, check


@dataclass(frozen=True)
class _Text:
    x_mm: float
    baseline_mm: float
    size_mm: float
    text: str
    bold: bool = False


def _texts(spec: TargetSpec, layout: PageLayout) -> list[_Text]:
    room = layout.width_mm - PAGE_MARGIN_MM - layout.info_x_mm
    out = []
    for (line, nominal, baseline, bold) in zip(info_lines(spec, layout), (3.0, 2.4, 2.4), (3.0, 6.8, 10.4),
                                               (True, False, False)):
        font = FONT + ("-Bold" if bold else "")
        width = stringWidth(line, font, nominal)
        size = nominal if width <= room else nominal * room / width
        out.append(_Text(layout.info_x_mm, layout.info_y_mm + baseline, size, line, bold))
    return out


def _scale_bar_shapes(layout: PageLayout) -> tuple[Rect, list[Rect]]:
    bar = layout.scale_bar
    ticks = []
    width = 0.3
    for k in range(11):
        x = bar.x_mm + 10.0 * k - width / 2
        x = min(max(x, bar.x_mm), bar.x_mm + SCALE_BAR_MM - width)
        height = 3.0 if k in (0, 5, 10) else 2.2
        ticks.append(Rect(x, bar.y_mm, width, height))
    return bar, ticks


def spec_yaml(spec: TargetSpec) -> str:
    return yaml.safe_dump(spec.to_dict(), sort_keys=False)


# ---------------------------------------------------------------------------------------- writers
@dataclass(frozen=True)
class PrintedTarget:
    """What :func:`print_target` wrote: the file, the page layout and any warnings."""

    path: Path
    spec: TargetSpec
    layout: PageLayout
    warnings: tuple[str, ...] = field(default=())


def _num(value: float) -> str:
    text = f"{value:.4f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def svg_text(spec, page: str = "auto") -> tuple[str, PageLayout]:
    """The SVG document of ``spec`` on ``page`` and its layout (user units = mm)."""
    spec = load_target(spec)
    layout = page_layout(spec, page)
    shapes = target_shapes(spec).moved(layout.pattern_x_mm, layout.pattern_y_mm)
    W, H = _num(layout.width_mm), _num(layout.height_mm)
    title, *_ = info_lines(spec, layout)
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="{_SVG_NS}" version="1.1" width="{W}mm" height="{H}mm" viewBox="0 0 {W} {H}">',
        f"<title>{escape(title)}</title>",
        f"<desc>{escape(spec_yaml(spec))}</desc>",
        f'<rect id="page" x="0" y="0" width="{W}" height="{H}" fill="#ffffff"/>',
        f'<g id="pattern" fill="#000000" data-origin-x-mm="{_num(layout.pattern_x_mm)}" '
        f'data-origin-y-mm="{_num(layout.pattern_y_mm)}">',
    ]
    for s in shapes.squares:
        out.append(f'<rect class="square" x="{_num(s.x_mm)}" y="{_num(s.y_mm)}" '
                   f'width="{_num(s.w_mm)}" height="{_num(s.h_mm)}"/>')
    for m in shapes.markers:
        d = "".join(f"M{_num(c.x_mm)} {_num(c.y_mm)}h{_num(c.w_mm)}v{_num(c.h_mm)}h{_num(-c.w_mm)}z" for c in m.cells)
        out.append(f'<path class="marker" data-id="{m.id}" d="{d}"/>')
    for c in shapes.circles:
        out.append(f'<circle class="circle" cx="{_num(c.cx_mm)}" cy="{_num(c.cy_mm)}" r="{_num(c.r_mm)}"/>')
    out.append("</g>")
    bar, ticks = _scale_bar_shapes(layout)
    out.append('<g id="info" fill="#000000">')
    out.append(f'<rect id="scale-bar" x="{_num(bar.x_mm)}" y="{_num(bar.y_mm)}" '
               f'width="{_num(bar.w_mm)}" height="{_num(bar.h_mm)}"/>')
    for t in ticks:
        out.append(f'<rect class="tick" x="{_num(t.x_mm)}" y="{_num(t.y_mm)}" '
                   f'width="{_num(t.w_mm)}" height="{_num(t.h_mm)}"/>')
    for t in _texts(spec, layout):
        weight = ' font-weight="bold"' if t.bold else ""
        out.append(f'<text x="{_num(t.x_mm)}" y="{_num(t.baseline_mm)}" font-family="Helvetica, Arial, sans-serif" '
                   f'font-size="{_num(t.size_mm)}"{weight}>{escape(t.text)}</text>')
    out.append("</g>")
    out.append("</svg>")
    return "\n".join(out) + "\n", layout


def write_svg(spec, path, page: str = "auto") -> PrintedTarget:
    """Write ``spec`` as an SVG page at exact scale (mm user units); see :func:`page_layout`."""
    spec = load_target(spec)
    text, layout = svg_text(spec, page)
    path = Path(path)
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise BadInputFileError(f"{path}: cannot write it ({exc.strerror or exc})") from None
    return PrintedTarget(path, spec, layout, layout.warnings)


def write_pdf(spec, path, page: str = "auto") -> PrintedTarget:
    """Write ``spec`` as a one-page vector PDF at exact scale (reportlab); see :func:`page_layout`."""
    spec = load_target(spec)
    layout = page_layout(spec, page)
    shapes = target_shapes(spec).moved(layout.pattern_x_mm, layout.pattern_y_mm)
    path = Path(path)
    W, H = layout.width_mm, layout.height_mm
    title, *_ = info_lines(spec, layout)
    canvas = Canvas(str(path), pagesize=(W * PT_PER_MM, H * PT_PER_MM), invariant=1)
    canvas.setTitle(title)
    canvas.setAuthor("hecal")
    canvas.setCreator("hecal target print")
    canvas.setSubject(spec_yaml(spec))
    canvas.setViewerPreference("PrintScaling", "None")
    canvas.saveState()
    # from here on one unit is one millimetre and y runs down the page, as in the SVG
    canvas.transform(PT_PER_MM, 0, 0, -PT_PER_MM, 0, H * PT_PER_MM)
    canvas.setFillGray(0)
    for s in shapes.squares:
        canvas.rect(s.x_mm, s.y_mm, s.w_mm, s.h_mm, stroke=0, fill=1)
    for m in shapes.markers:
        p = canvas.beginPath()
        for c in m.cells:
            p.rect(c.x_mm, c.y_mm, c.w_mm, c.h_mm)
        canvas.drawPath(p, stroke=0, fill=1, fillMode=FILL_NON_ZERO)
    for c in shapes.circles:
        canvas.circle(c.cx_mm, c.cy_mm, c.r_mm, stroke=0, fill=1)
    bar, ticks = _scale_bar_shapes(layout)
    for r in (bar, *ticks):
        canvas.rect(r.x_mm, r.y_mm, r.w_mm, r.h_mm, stroke=0, fill=1)
    canvas.restoreState()
    for t in _texts(spec, layout):
        canvas.setFont(FONT + ("-Bold" if t.bold else ""), t.size_mm * PT_PER_MM)
        canvas.drawString(t.x_mm * PT_PER_MM, (H - t.baseline_mm) * PT_PER_MM, t.text)
    canvas.showPage()
    try:
        canvas.save()
    except OSError as exc:
        raise BadInputFileError(f"{path}: cannot write it ({exc.strerror or exc})") from None
    return PrintedTarget(path, spec, layout, layout.warnings)


def print_target(spec, path, page: str = "auto") -> PrintedTarget:
    """Write ``spec`` at exact scale as SVG or PDF, chosen by ``path``'s suffix."""
    suffix = Path(path).suffix.lower()
    if suffix == ".svg":
        return write_svg(spec, path, page)
    if suffix == ".pdf":
        return write_pdf(spec, path, page)
    raise BadInputError(f"{path}: name the output .svg or .pdf (vector, exact scale); for a raster "
                        "preview use hecal target show SPEC -o preview.png")


def preview_png(spec, path, pixels_per_mm: float = 4.0) -> Path:
    """Write :meth:`TargetSpec.texture` at ``pixels_per_mm`` (margin included) as an image file."""
    spec = load_target(spec)
    if not np.isfinite(pixels_per_mm) or pixels_per_mm <= 0:
        raise BadInputError(f"pixels per mm = {pixels_per_mm!r} must be a positive number")
    w, h = ((spec.pattern_size_m + 2 * spec.margin_m) * pixels_per_mm * 1e3).tolist()
    if max(w, h) > 20000 or w * h > MAX_PREVIEW_PIXELS:
        raise BadInputError(f"a {w:.0f} x {h:.0f} px preview is too large: use fewer pixels per mm")
    image, _ = texture_image(spec, pixels_per_mm * 1e3)
    path = Path(path)
    try:
        ok = cv2.imwrite(str(path), image)
    except cv2.error:
        ok = False
    if not ok:
        raise BadInputFileError(f"{path}: cannot write the preview (use a .png name in a writable folder)")
    return path


__all__ = [
    "PageLayout", "PrintedTarget", "page_layout", "parse_page", "preview_png", "print_target", "svg_text", "write_pdf",
    "write_svg",
]
