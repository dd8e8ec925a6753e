"""``hecal report``: one self-contained HTML page about a solved session, readable offline.

:func:`build_report` reads a session folder (``session.yaml``, ``stations.jsonl``, ``result.json``;
opened read-only, nothing in it changes) and writes ``report.html`` with, in this order:

* the verdict: Chen's uniqueness verdict, the held-out verification, rejected and failed stations,
  warnings, and in dry-runs the error against the simulated truth;
* the result: the transform, quaternion (x, y, z, w), translation (mm), URDF roll-pitch-yaw and
  the 1-sigma uncertainty;
* the ready-to-paste forms (:mod:`hecal.outputs.forms`) with the frame names given;
* the plots: verification error against N (when ``result["verification"]["against_n"]`` exists;
  otherwise a line says it is absent), the prediction error at each held-out station, per-station
  residuals, the station layout around the target and the detection quality per station;
* a table of the stations and the settings the session was run with;
* where the folder holds checks of the result (``DIR/checks.jsonl``, ``hecal check``), a section
  after the verdict that plots them over time and lists them.

The plots are drawn with matplotlib's Agg renderer (no display), embedded as base64 PNG so the
page is one file, and also written next to it as ``<stem>-<plot>.png``.
"""

from __future__ import annotations

import base64
import html
import io
import math
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

import hecal
from hecal.acquisition.checks import read_checks
from hecal.acquisition.session import Session
from hecal.errors import BadInputError, BadInputFileError, HecalError
from hecal.fileio import check_output_path, read_json_file, read_yaml_file
from hecal.geometry.motions import robot_side
from hecal.geometry.se3 import invert, transform_from_pose_vector
from hecal.outputs.forms import FrameNames, forms_from_result, urdf_rpy_from_matrix

#: The plots, in page order: key (file suffix) -> title.
PLOTS = {
    "verification-vs-n": "Verification error against the number of stations N",
    "verification": "Prediction error at the held-out stations",
    "residuals": "Per-station residuals of the solution",
    "layout": "Station layout around the target",
    "quality": "Detection quality per station",
}
COLORS = {"used": "#1f77b4", "held-out": "#ff7f0e", "rejected": "#d62728", "failed": "#7f7f7f"}
_N_KEYS = ("n_train", "n", "N", "n_solved", "n_stations", "num_stations", "stations_solved", "stations", "count")


@dataclass
class Report:
    """What :func:`build_report` wrote.

    Attributes:
        html_path: the page.
        png_paths: plot key (:data:`PLOTS`) -> PNG file next to the page, for the plots drawn.
        absent: one line per plot (or part) that could not be drawn, saying what was missing.
    """

    html_path: Path
    png_paths: dict = field(default_factory=dict)
    absent: list = field(default_factory=list)


# ------------------------------------------------------------------------------ reading


def load_result(source) -> dict:
    """A solved result as a dict: ``SOURCE/result.json`` of a session folder, or the file ``SOURCE``
    that ``hecal solve ... -o FILE`` wrote (JSON; YAML when it ends .yaml/.yml). A one-line error
    when it is missing, unreadable or not a hecal result."""
    source = Path(source)
    if not source.exists():
        raise BadInputFileError(f"{source}: no such session folder or result file: check the path")
    path = source if source.is_file() else source / "result.json"
    if not path.exists():
        raise BadInputFileError(f"{path} not found: solve the session first (hecal solve {source})")
    advice = (": give a solved session folder, or the result file that hecal solve -o wrote" if path == source
              else ": solve the session again")
    if path.suffix.lower() in (".yaml", ".yml"):
        data = read_yaml_file(path, "a hecal result (YAML)", advice[2:], advice=advice)
    else:
        data = read_json_file(path, "a hecal result (JSON)", advice[2:], advice=advice)
    if not isinstance(data, dict) or "transform" not in data or "frames" not in data:
        raise BadInputFileError(f"{path} is not a hecal result (no transform and frames){advice}")
    return data


def _station_name(record: dict) -> str:
    return str(record.get("name", record["index"]))


# ------------------------------------------------------------------------------ plots


def _figure(width_in: float, height_in: float):
    from matplotlib.figure import Figure  # Figure objects render with Agg; no pyplot, no display

    return Figure(figsize=(width_in, height_in), dpi=100, layout="constrained")


def _png(fig) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", facecolor="white")
    return buffer.getvalue()


def _number(value):
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None


def _pick(row: dict, quantity: str, predicted: bool) -> float | None:
    """A ``quantity`` (``rotation`` / ``translation``) of a row in mrad / mm, RMS first, by its unit suffix.

    ``predicted``: the predicted error (keys with ``predicted``) instead of the measured one.
    """
    scales = {"rotation": (("_mrad", 1.0), ("_rad", 1e3)), "translation": (("_mm", 1.0), ("_m", 1e3))}[quantity]
    candidates = [k for k in row if quantity in k.lower() and ("predicted" in k.lower()) == predicted]
    candidates.sort(key=lambda k: (0 if "rms" in k.lower() else 1 if "mean" in k.lower() else 2, len(k), k))
    for key in candidates:
        for suffix, scale in scales:
            if key.endswith(suffix) and _number(row[key]) is not None and math.isfinite(row[key]):
                return _number(row[key]) * scale
    return None


def against_n_table(verification: dict) -> dict | None:
    """The table against N from ``verification["against_n"]`` as arrays, or None if there is none.

    Returns ``{"n", "rotation_mrad", "translation_mm"}`` (measured RMS) and, when the rows have
    them, ``predicted_rotation_mrad`` and ``predicted_translation_mm``. Reads a list of rows
    (``[{"n_train": 4, "rms_rotation_mrad": .., "rms_translation_mm": .., ..}, ..]``), a dict of
    columns (``{"n": [..], "rms_rotation_mrad": [..]}``), a dict of rows keyed by N, or any of those
    under ``rows`` / ``table``. Units come from the key suffixes (``_mrad``, ``_rad``, ``_mm``, ``_m``).
    """
    data = verification.get("against_n") if isinstance(verification, dict) else None
    if isinstance(data, dict) and any(isinstance(data.get(k), list) for k in ("rows", "table")):
        data = next(data[k] for k in ("rows", "table") if isinstance(data.get(k), list))
    rows = []
    if isinstance(data, list):
        rows = [r for r in data if isinstance(r, dict)]
    elif isinstance(data, dict):
        n_key = next((k for k in _N_KEYS if isinstance(data.get(k), list)), None)
        if n_key is not None:
            columns = {k: v for k, v in data.items() if isinstance(v, list) and len(v) == len(data[n_key])}
            rows = [{k: v[i] for k, v in columns.items()} for i in range(len(data[n_key]))]
        elif "error" not in data:
            rows = [{**v, "n": k} for k, v in data.items() if isinstance(v, dict)]
    table = []
    for row in rows:
        n = next((row[k] for k in _N_KEYS if k in row), None)
        if isinstance(n, list):
            n = len(n)
        try:
            n = float(n)
        except (TypeError, ValueError):
            continue
        rot, trans = _pick(row, "rotation", False), _pick(row, "translation", False)
        if rot is not None and trans is not None and math.isfinite(n):
            table.append((n, rot, trans, _pick(row, "rotation", True), _pick(row, "translation", True)))
    if not table:
        return None
    table.sort(key=lambda r: r[0])
    out = {"n": np.array([r[0] for r in table]), "rotation_mrad": np.array([r[1] for r in table]),
           "translation_mm": np.array([r[2] for r in table])}
    for k, key in ((3, "predicted_rotation_mrad"), (4, "predicted_translation_mm")):
        if all(r[k] is not None for r in table):
            out[key] = np.array([r[k] for r in table])
    return out


def plot_verification_vs_n(table: dict) -> bytes:
    """Held-out rotation (mrad) and translation (mm) error against N: measured, predicted, 1/sqrt(N) guide."""
    from matplotlib.ticker import MaxNLocator

    n = table["n"]
    fig = _figure(10, 3.6)
    axes = fig.subplots(1, 2)
    for ax, key, label in ((axes[0], "rotation_mrad", "rotation error (mrad)"),
                           (axes[1], "translation_mm", "translation error (mm)")):
        values = table[key]
        ax.plot(n, values, "o-", color=COLORS["used"], label="measured RMS at held-out stations")
        if f"predicted_{key}" in table:
            ax.plot(n, table[f"predicted_{key}"], "s--", color=COLORS["held-out"], label="predicted RMS")
        if len(n) > 1 and n[0] > 0:
            guide = np.linspace(n.min(), n.max(), 50)
            ax.plot(guide, values[0] * np.sqrt(n[0] / guide), ":", color="0.4", label="∝ 1/√N (Tsai & Lenz, Sec. III)")
        shown = np.concatenate([values, table.get(f"predicted_{key}", values)])
        ax.set_ylim(0, max(float(np.max(shown)) * 1.3, 1e-6))
        ax.set_xlim(n.min() - 1, n.max() + 1)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("stations solved on, N")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    fig.suptitle(PLOTS["verification-vs-n"])
    return _png(fig)


def plot_verification(verification: dict) -> bytes:
    """Bars of the prediction error at each held-out station, with the RMS as a dashed line."""
    names = [str(s) for s in verification["stations_predicted"]]
    fig = _figure(10, 3.4)
    axes = fig.subplots(1, 2)
    for ax, key, label in ((axes[0], "rotation_mrad", "rotation error (mrad)"),
                           (axes[1], "translation_mm", "translation error (mm)")):
        values = np.asarray(verification[key], dtype=float)
        ax.bar(names, values, color=COLORS["held-out"], label="measured")
        predicted = verification.get(f"predicted_{key}")
        if isinstance(predicted, list) and len(predicted) == len(names):
            ax.plot(names, [np.nan if p is None else p for p in predicted], "_", color="k", ms=24, mew=2,
                    label="predicted RMS")
        rms = float(np.sqrt(np.mean(values**2)))
        ax.axhline(rms, ls="--", color="0.3", label=f"RMS {rms:.3g}")
        ax.set_xlabel("held-out station")
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    solved = len(verification.get("stations_solved_on", []))
    fig.suptitle(f"{PLOTS['verification']} (solved on {solved} stations, camera pose predicted from the robot pose)")
    return _png(fig)


def plot_residuals(result: dict) -> bytes:
    """Per-station rotation (mrad) and translation (mm) residuals; rejected stations marked."""
    residuals = result["residuals"]
    names = [str(r["station"]) for r in residuals]
    rejected = [str(k) for k in (result.get("stations_rejected") or {})]
    fig = _figure(10, 3.6)
    axes = fig.subplots(1, 2)
    for ax, key, scale, label in ((axes[0], "rotation_rad", 1e3, "rotation residual (mrad)"),
                                  (axes[1], "translation_m", 1e3, "translation residual (mm)")):
        values = np.array([r[key] for r in residuals], dtype=float) * scale
        ax.bar(names, values, color=COLORS["used"], label="used")
        if rejected:
            ax.bar(rejected, np.zeros(len(rejected)), color=COLORS["rejected"])
            ax.plot(rejected, np.zeros(len(rejected)), "x", color=COLORS["rejected"], ms=10, mew=2,
                    label="rejected (left out)")
        ax.set_xlabel("station")
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{PLOTS['residuals']} ({result.get('frames')}, method {result.get('method')})")
    return _png(fig)


#: The plot of the checks (``hecal check``), drawn when the session folder holds some.
CHECKS_PLOT = ("checks", "Checks of the calibration over time (hecal check)")


def plot_checks(checks: list[dict]) -> bytes:
    """The RMS differences of every check (rotation mrad, translation mm) in order, beside what the
    stored model allowed, a PASS green and a FAIL red."""
    fig = _figure(10, 4.0)
    axes = fig.subplots(1, 2)
    x = np.arange(len(checks))
    labels = [str(c.get("time_utc", ""))[:16].replace("T", " ") for c in checks]
    colors = ["#2ca02c" if c.get("verdict") == "PASS" else "#d62728" for c in checks]
    for ax, key, label in ((axes[0], "rotation_mrad", "camera pose difference, rotation (mrad)"),
                           (axes[1], "translation_mm", "camera pose difference, translation (mm)")):
        measured = np.array([_number(c.get(f"rms_{key}")) or np.nan for c in checks], dtype=float)
        allowed = np.array([float(np.sqrt(np.mean(np.square(c[f"allowed_{key}"]))))
                            if isinstance(c.get(f"allowed_{key}"), list) and c[f"allowed_{key}"] else np.nan
                            for c in checks], dtype=float)
        ax.plot(x, allowed, "_", color="k", ms=18, mew=2, label="allowed RMS")
        ax.scatter(x, measured, c=colors, zorder=3, label="measured RMS (green PASS, red FAIL)")
        ax.set_yscale("log")
        ax.set_xticks(x, labels, rotation=30, ha="right", fontsize=7)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.legend(*axes[0].get_legend_handles_labels(), fontsize=8, loc="outside lower center", ncol=2, frameon=False)
    fig.suptitle(f"{CHECKS_PLOT[1]}: {len(checks)} check(s)")
    return _png(fig)


def _checks_html(checks: list[dict], figure: str, problems: list[str]) -> str:
    rows = "".join(
        f"<tr><td>{_e(c.get('time_utc'))}</td><td>{_e(c.get('verdict'))}</td>"
        f"<td>{_e(', '.join(str(s) for s in c.get('stations') or []))}</td><td>{_e(c.get('line', ''))}</td></tr>"
        for c in checks)
    notes = "".join(f'<p class="absent">{_e(p)}</p>' for p in problems)
    return (f"{figure}{notes}<table><thead><tr><th>time (UTC)</th><th>verdict</th><th>stations</th><th>answer</th>"
            f"</tr></thead><tbody>{rows}</tbody></table>")


def station_layout(result: dict, metadata: dict, records: list[dict]) -> list[dict]:
    """Camera poses in the target frame, one dict per station: ``name``, ``role``, ``cam2target`` (4, 4).

    Measured stations use ``inv(target2cam)``; failed ones are placed from their robot pose (or
    the planned one) through the solution: ``cam2target = inv(Y) @ M @ X`` (M: the robot side).
    """
    used = {str(s) for s in result.get("stations_used", [])}
    held_out = {str(s) for s in (result.get("verification") or {}).get("stations_predicted", [])}
    rejected = {str(s) for s in (result.get("stations_rejected") or {})}
    x = np.asarray(result["transform"], dtype=float)
    fixed = (result.get("fixed_transform") or {}).get("transform")
    plan = metadata.get("plan") if isinstance(metadata.get("plan"), list) else []
    out = []
    for record in records:
        name = _station_name(record)
        if record["status"] == "ok" and record.get("target2cam") is not None:
            cam2target = invert(np.asarray(record["target2cam"], dtype=float))
            role = "rejected" if name in rejected else "held-out" if name in held_out else "used"
            if role == "used" and used and name not in used:
                role = "rejected"
        else:
            pose = record.get("gripper2base")
            if pose is not None:
                gripper2base = np.asarray(pose, dtype=float)
            elif record["index"] < len(plan):
                gripper2base = transform_from_pose_vector(np.asarray(plan[record["index"]], dtype=float))
            else:
                continue
            if fixed is None:
                continue
            m = robot_side(gripper2base[None], result.get("setup", metadata.get("setup")))[0]
            cam2target = invert(np.asarray(fixed, dtype=float)) @ m @ x
            role = "failed"
        out.append({"name": name, "role": role, "cam2target": cam2target})
    return out


def _target_outline_m(metadata: dict) -> np.ndarray | None:
    """``(5, 3)`` closed outline (target frame, m) of the target's features, or None."""
    try:
        from hecal.vision.targets import load_target

        points = np.asarray(load_target(metadata["target"]).object_points, dtype=float)
    except (KeyError, HecalError, ValueError, TypeError):
        return None
    lo, hi = points[:, :2].min(axis=0), points[:, :2].max(axis=0)
    return np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0], [lo[0], lo[1], 0]])


def plot_layout(stations: list[dict], outline) -> bytes:
    """3D view and top view (target frame, mm) of the camera at each station, optical axes drawn."""
    fig = _figure(11, 5.2)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    centres = np.array([s["cam2target"][:3, 3] for s in stations]) * 1e3
    axes_z = np.array([s["cam2target"][:3, 2] for s in stations])
    span = max(float(np.max(np.linalg.norm(centres, axis=1))), 1.0)
    if outline is not None:
        o = np.asarray(outline) * 1e3
        for ax in (ax3, ax2):
            kw = {"color": "k", "lw": 1.5}
            ax.plot(o[:, 0], o[:, 1], *([o[:, 2]] if ax is ax3 else []), **kw)
        ax2.fill(o[:, 0], o[:, 1], color="0.85", label="target")
    for k, (axis, color) in enumerate(zip(np.eye(3), ("r", "g", "b"))):
        tip = axis * span * 0.15
        ax3.plot([0, tip[0]], [0, tip[1]], [0, tip[2]], color=color, lw=2, label="target xyz" if k == 0 else None)
    shown = set()
    for s, c, z in zip(stations, centres, axes_z):
        color = COLORS[s["role"]]
        label = None if s["role"] in shown else {"used": "measured", "held-out": "measured, held out in verification",
                                                  "rejected": "rejected", "failed": "failed (planned pose)"}[s["role"]]
        shown.add(s["role"])
        filled = s["role"] != "failed"
        tip = c + z * np.linalg.norm(c) * 0.25
        ax3.scatter(*c, color=color if filled else "none", edgecolors=color, s=36, depthshade=False, label=label)
        ax3.plot([c[0], tip[0]], [c[1], tip[1]], [c[2], tip[2]], color=color, lw=1)
        ax2.scatter(c[0], c[1], color=color if filled else "none", edgecolors=color, s=36, label=label)
        ax2.plot([c[0], tip[0]], [c[1], tip[1]], color=color, lw=1)
        ax2.annotate(s["name"], (c[0], c[1]), textcoords="offset points", xytext=(4, 4), fontsize=8)
    extent = np.vstack([centres, np.zeros((1, 3))] + ([np.asarray(outline) * 1e3] if outline is not None else []))
    middle = (extent.max(axis=0) + extent.min(axis=0)) / 2
    half = max(float(np.max(extent.max(axis=0) - extent.min(axis=0))) / 2 * 1.1, 1.0)
    ax3.set_xlim(middle[0] - half, middle[0] + half)
    ax3.set_ylim(middle[1] - half, middle[1] + half)
    ax3.set_zlim(middle[2] - half, middle[2] + half)
    ax3.set_box_aspect((1, 1, 1))
    if np.mean(centres[:, 2]) < 0:
        ax3.invert_zaxis()  # cameras on the -z side of the target: keep them above it in the picture
    ax3.set_xlabel("x (mm)")
    ax3.set_ylabel("y (mm)")
    ax3.set_zlabel("z (mm)")
    ax3.set_title("cameras in the target frame")
    ax3.legend(fontsize=7, loc="upper left")
    ax2.set_aspect("equal", adjustable="datalim")
    ax2.set_xlabel("target x (mm)")
    ax2.set_ylabel("target y (mm)")
    ax2.set_title("top view, optical axes")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7)
    fig.suptitle(PLOTS["layout"])
    return _png(fig)


def plot_quality(records: list[dict], thresholds: dict) -> bytes:
    """Features, reprojection RMS (px), coverage (%) and flip-ambiguity ratio per station, thresholds drawn."""
    names = [_station_name(r) for r in records]
    quality = [r.get("quality") or {} for r in records]
    failed = [r["status"] != "ok" for r in records]
    fig = _figure(10, 6.2)
    axes = fig.subplots(2, 2, sharex=True).ravel()
    panels = (
        ("points", 1.0, "features detected", "min_points", "min"),
        ("rms_px", 1.0, "reprojection RMS (px)", "max_rms_px", "max"),
        ("coverage", 100.0, "image coverage (%)", "min_coverage", "min"),
        ("ambiguity", 1.0, "flip ambiguity (other / chosen RMS)", "min_ambiguity", "min"),
    )
    x = np.arange(len(names))
    for ax, (key, scale, label, limit_key, kind) in zip(axes, panels):
        values = np.array([_number(q.get(key)) if _number(q.get(key)) is not None else np.nan for q in quality]) * scale
        colors = [COLORS["failed"] if f else COLORS["used"] for f in failed]
        if key == "ambiguity":
            ax.set_yscale("log")
            ax.bar(x, np.where(np.isfinite(values), values, 1.0) - 1.0, bottom=1.0, color=colors)
        else:
            ax.bar(x, np.nan_to_num(values), color=colors)
        limit = _number(thresholds.get(limit_key)) if isinstance(thresholds, dict) else None
        if limit is not None and limit > 0:
            ax.axhline(limit * scale, ls="--", color=COLORS["rejected"], lw=1, label=f"{kind} {limit * scale:g}")
            ax.legend(fontsize=8)
        for k in np.flatnonzero(failed):
            ax.text(x[k], 0.02, "failed", rotation=90, ha="center", va="bottom", fontsize=7,
                    color=COLORS["rejected"], transform=ax.get_xaxis_transform())
        finite = values[np.isfinite(values)]
        top = max(float(finite.max()) if len(finite) else 1.0, (limit or 0.0) * scale)
        if key == "ambiguity":
            no_flip = [k for k, q in enumerate(quality) if not failed[k] and q and q.get(key) is None]
            for k in no_flip:
                ax.text(x[k], 0.9, "∞", ha="center", va="center", fontsize=12, color=COLORS["used"],
                        transform=ax.get_xaxis_transform())
            if no_flip:
                ax.text(0.01, 0.97, "∞: IPPE found no second (flipped) pose", transform=ax.transAxes, va="top",
                        fontsize=8, color="0.3")
            ax.set_ylim(1.0, max(top, 10.0) * 3)
        else:
            ax.set_ylim(0, top * 1.15 if top > 0 else 1.0)
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
    for ax in axes[2:]:
        ax.set_xticks(x, names)
        ax.set_xlabel("station")
    fig.suptitle(PLOTS["quality"])
    return _png(fig)


# ------------------------------------------------------------------------------ HTML

_CSS = """
body { font-family: "DejaVu Sans", "Liberation Sans", Arial, sans-serif; margin: 0 auto; max-width: 1120px;
       padding: 16px 24px 48px; color: #1b1b1b; background: #fff; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
h2 { border-bottom: 2px solid #ddd; padding-bottom: 4px; margin-top: 1.6em; }
h3 { font-size: 1.05em; margin: 1.2em 0 0.3em; }
.meta { color: #555; font-size: 0.9em; }
.verdict { padding: 10px 14px; border-radius: 6px; border-left: 8px solid; margin: 8px 0; }
.verdict.ok { background: #eaf6ea; border-color: #2e7d32; }
.verdict.warn { background: #fff6e0; border-color: #ef8f00; }
.verdict.bad { background: #fdeaea; border-color: #c62828; }
.verdict .word { font-size: 1.3em; font-weight: bold; }
table { border-collapse: collapse; margin: 6px 0; font-size: 0.92em; }
td, th { border: 1px solid #ccc; padding: 3px 8px; text-align: right; vertical-align: top; }
th { background: #f3f3f3; } td.text, th.text { text-align: left; }
table.matrix td { font-family: "DejaVu Sans Mono", monospace; border: none; padding: 1px 10px; }
pre { background: #f6f8fa; border: 1px solid #ddd; padding: 8px 10px; overflow-x: auto; font-size: 0.85em;
      white-space: pre-wrap; overflow-wrap: anywhere; }
figure { margin: 18px 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { color: #444; font-size: 0.9em; }
.absent { color: #8a5a00; background: #fff8e6; padding: 6px 10px; border-radius: 4px; }
ul.checks li { margin: 2px 0; } tr.failed td { color: #777; } tr.rejected td { color: #c62828; }
@media print { figure { break-inside: avoid; } }
"""


def _e(value) -> str:
    return html.escape(str(value), quote=True)


def _fmt(value, digits: int = 4) -> str:
    if isinstance(value, bool) or value is None:
        return str(value).lower() if isinstance(value, bool) else "null"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.{digits}g}"
    if isinstance(value, list) and all(isinstance(v, (int, float)) for v in value):
        return "[" + ", ".join(_fmt(v, digits) for v in value) + "]"
    return str(value)


def _kv_table(pairs) -> str:
    rows = "".join(f'<tr><th class="text">{_e(k)}</th><td class="text">{_e(v)}</td></tr>' for k, v in pairs)
    return f"<table>{rows}</table>"


def _ratio_text(ratios) -> str:
    ratios = ratios if isinstance(ratios, dict) else {}
    return ", ".join(f"{_fmt(ratios.get(k), 3)} {k}" for k in ("rotation", "translation"))


def _prediction_checks(v: dict) -> list[str]:
    """hecal's and Tsai & Lenz's predicted errors over the measured hold-out RMS, in one line (under the
    held-out verification plot: a line in the verdict would push the plots down the page)."""
    parts = []
    if "predicted_rms_rotation_mrad" in v:
        parts.append(f"hecal {_ratio_text(v.get('predicted_ratio_to_measured'))} (the held-out camera pose, "
                     f"first order: {_fmt(v['predicted_rms_rotation_mrad'], 3)} mrad, "
                     f"{_fmt(v.get('predicted_rms_translation_mm'), 3)} mm)")
    tl = v.get("tsai_lenz")
    if isinstance(tl, dict):
        parts.append(f"Tsai & Lenz {_ratio_text(tl.get('ratio_to_measured'))} (eqs. 29, 31, the error of X alone: "
                     f"{_fmt(tl.get('rotation_mrad'), 3)} mrad, {_fmt(tl.get('translation_mm'), 3)} mm)")
    return ["predicted / measured: " + "; ".join(parts)] if parts else []


def _verdict_html(result: dict) -> str:
    """The top box: the final verdict (PASS / CHECK / FAIL, as the command's last line says) where the
    result has one, else Chen's verdict on the motions; then the checks behind it."""
    analysis = result.get("analysis") or {}
    final = result.get("verdict")
    if final:
        word, headline = final["word"], final["line"].split(": ", 1)[-1]
        css = {"PASS": "ok", "CHECK": "warn"}.get(word, "bad")
    else:
        word, headline = analysis.get("verdict", "unknown"), analysis.get("message", "")
        css = {"unique": "ok", "translation-free": "warn", "ambiguous": "warn"}.get(word, "bad")
    checks = [f"motions: {analysis['message']}"] if final and analysis.get("message") else []
    v = result.get("verification") or {}
    if "rms_rotation_mrad" in v:
        checks.append(
            f"held-out verification: solved on {len(v.get('stations_solved_on', []))} stations, predicted the camera "
            f"pose at {len(v.get('stations_predicted', []))}: RMS {v['rms_rotation_mrad']:.3f} mrad, "
            f"{v['rms_translation_mm']:.3f} mm (max {v.get('max_rotation_mrad', float('nan')):.3f} mrad, "
            f"{v.get('max_translation_mm', float('nan')):.3f} mm)")
    elif "error" in v:
        checks.append(f"held-out verification not done: {v['error']}")
    else:
        checks.append("held-out verification: absent from result.json")
    if result.get("std_rotation_rad") and result.get("std_translation_m"):
        rot = ", ".join(f"{s * 1e3:.3f}" for s in result["std_rotation_rad"])
        trans = ", ".join(f"{s * 1e3:.3f}" for s in result["std_translation_m"])
        checks.append(f"1-sigma uncertainty: rotation ({rot}) mrad, translation ({trans}) mm")
    reproj = result.get("reprojection") or {}
    if "rms_px_after" in reproj:
        checks.append(f"reprojection RMS {reproj.get('rms_px_before', float('nan')):.3f} px from the pose solve, "
                      f"{reproj['rms_px_after']:.3f} px after the pixel refinement")
    for name, reason in (result.get("stations_rejected") or {}).items():
        checks.append(f"station {name} rejected: {reason}")
    for name, reason in (result.get("stations_failed") or {}).items():
        checks.append(f"station {name} failed: {reason}")
    warnings = [*(result.get("warnings") or []), *(analysis.get("warnings") or []), *(v.get("warnings") or [])]
    for name, reason in (v.get("outliers") or {}).items() if isinstance(v.get("outliers"), dict) else ():
        checks.append(f"station {name} is an outlier in cross-validation: {reason}")
    for warning in dict.fromkeys(str(w) for w in warnings):
        checks.append(f"warning: {warning}")
    if isinstance(result.get("error"), dict):
        e = result["error"]
        checks.append(f"dry-run error against the simulated truth: {e.get('rotation_mrad', float('nan')):.3f} mrad, "
                      f"{e.get('translation_mm', float('nan')):.3f} mm")
    items = "".join(f"<li>{_e(c)}</li>" for c in checks)
    return (f'<div class="verdict {css}"><span class="word">{_e(word)}</span> &mdash; '
            f'{_e(headline)}</div><ul class="checks">{items}</ul>')


def _result_html(result: dict) -> str:
    x = np.asarray(result["transform"], dtype=float)
    matrix = "".join("<tr>" + "".join(f"<td>{v: .6f}</td>" for v in row) + "</tr>" for row in x)
    t_mm = x[:3, 3] * 1e3
    rpy = urdf_rpy_from_matrix(x[:3, :3])
    q = result.get("quaternion_xyzw") or []
    used = result.get("stations_used", [])
    rows = [
        ("frames", f"{result['frames']} ({result.get('setup')}): maps camera points into the "
                   f"{'flange' if result['frames'] == 'cam2gripper' else 'robot base'} frame"),
        ("method", result.get("method")),
        ("stations used", f"{len(used)}: {', '.join(map(str, used))}"),
        ("translation (mm)", ", ".join(f"{v:.3f}" for v in t_mm)),
        ("quaternion (x, y, z, w)", ", ".join(f"{v:.9f}" for v in q)),
        ("roll, pitch, yaw, fixed axes (deg)", ", ".join(f"{np.degrees(v):.4f}" for v in rpy)),
    ]
    if result.get("std_rotation_rad"):
        std = ", ".join(f"{v * 1e3:.3f}" for v in result["std_rotation_rad"])
        rows.append(("1-sigma rotation about x, y, z (mrad)", std))
    if result.get("std_translation_m"):
        std = ", ".join(f"{v * 1e3:.3f}" for v in result["std_translation_m"])
        rows.append(("1-sigma translation x, y, z (mm)", std))
    fixed = result.get("fixed_transform") or {}
    if fixed.get("transform") is not None:
        f = np.asarray(fixed["transform"], dtype=float)
        rows.append((f"{fixed.get('frames')} translation (mm)", ", ".join(f"{v:.3f}" for v in f[:3, 3] * 1e3)))
    if isinstance(result.get("truth"), dict):
        t = np.asarray(result["truth"]["transform"], dtype=float)
        rows.append(("simulated truth translation (mm)", ", ".join(f"{v:.3f}" for v in t[:3, 3] * 1e3)))
    return (f'<table class="matrix" aria-label="{_e(result["frames"])}">{matrix}</table>'
            f"<p class=\"meta\">{_e(result['frames'])}, 4x4, metres</p>" + _kv_table(rows))


def _forms_html(forms: dict) -> str:
    blocks = [
        ("ROS 2: static transform publisher", forms["ros2_static_transform_publisher"]),
        ("ROS 1: static transform publisher", forms["ros1_static_transform_publisher"]),
        ("easy_handeye calibration YAML (tf2)", forms["easy_handeye_yaml"].rstrip()),
        ("URDF fixed joint (origin rpy: fixed-axis roll, pitch, yaw in rad)", forms["urdf_joint"].rstrip()),
        ("UR pendant [x, y, z (mm), rx, ry, rz (rad)]", "[" + ", ".join(
            [f"{v:.3f}" for v in forms["ur_pendant_pose_mm_rad"][:3]]
            + [f"{v:.6f}" for v in forms["ur_pendant_pose_mm_rad"][3:]]) + "]"),
        ("URScript pose (m, rad)", forms["urscript_pose"]),
    ]
    notes = {"UR pendant [x, y, z (mm), rx, ry, rz (rad)]": forms["ur_pendant"]}
    out = [f"<p>parent frame <code>{_e(forms['parent_frame'])}</code>, child frame "
           f"<code>{_e(forms['child_frame'])}</code> (the camera's optical frame: z forward, x right, y down).</p>"]
    for title, text in blocks:
        note = f'<p class="meta">{_e(notes[title])}</p>' if title in notes else ""
        out.append(f"<h3>{_e(title)}</h3>{note}<pre>{_e(text)}</pre>")
    if forms["frames"] == "cam2base":
        out.append('<p class="meta">UR robots: the controller reports poses in its base frame, which ur_description '
                   "calls <code>base</code> (its <code>base_link</code> is turned 180&deg; about z): give "
                   "<code>--base-frame base</code> if the robot poses came from the controller.</p>")
    return "".join(out)


def _stations_html(records: list[dict], result: dict) -> str:
    residuals = {str(r["station"]): r for r in result.get("residuals", [])}
    held_out = {str(s) for s in (result.get("verification") or {}).get("stations_predicted", [])}
    rejected = result.get("stations_rejected") or {}
    head = ("station", "status", "features", "RMS (px)", "coverage (%)", "ambiguity", "residual (mrad)",
            "residual (mm)", "role / reason")
    rows = []
    for r in records:
        name = _station_name(r)
        q = r.get("quality") or {}
        res = residuals.get(name, {})
        if r["status"] != "ok":
            role, css = str(r.get("reason")), "failed"
        elif name in rejected:
            role, css = f"rejected: {rejected[name]}", "rejected"
        else:
            role, css = ("used, held out in verification" if name in held_out else "used"), ""
        amb = q.get("ambiguity")
        cells = [
            name, r["status"], _fmt(q.get("points")) if q else "",
            f"{q['rms_px']:.3f}" if _number(q.get("rms_px")) is not None else "",
            f"{q['coverage'] * 100:.1f}" if _number(q.get("coverage")) is not None else "",
            ("∞" if amb is None else f"{amb:.2f}") if q else "",
            f"{res['rotation_rad'] * 1e3:.3f}" if res else "", f"{res['translation_m'] * 1e3:.3f}" if res else "", role,
        ]
        tds = "".join(f'<td{" class=text" if k in (1, 8) else ""}>{_e(c)}</td>' for k, c in enumerate(cells))
        rows.append(f'<tr class="{css}">{tds}</tr>')
    ths = "".join(f"<th>{_e(h)}</th>" for h in head)
    return f"<table><tr>{ths}</tr>{''.join(rows)}</table>"


def _settings_html(metadata: dict, result: dict, names: FrameNames) -> str:
    rows = [(k, metadata[k]) for k in ("kind", "robot", "camera", "setup", "method", "started_utc", "hecal_version")
            if k in metadata]
    plan = metadata.get("plan")
    if isinstance(plan, list):
        rows.append(("stations planned", len(plan)))
    intr = metadata.get("intrinsics") or {}
    if "camera_matrix" in intr:
        k = np.asarray(intr["camera_matrix"], dtype=float)
        focal = ", ".join(f"{v:g}" for v in (k[0, 0], k[1, 1], k[0, 2], k[1, 2]))
        rows.append(("intrinsics fx, fy, cx, cy (px)", focal))
        rows.append(("distortion (OpenCV order)", _fmt(list(intr.get("dist_coeffs", [])), 6)))
        rows.append(("image size (px)", " x ".join(str(v) for v in intr.get("image_size", []))))
    for key, value in (metadata.get("target") or {}).items():
        rows.append((f"target {key}", _fmt(value, 6)))
    for key, value in (metadata.get("thresholds") or {}).items():
        rows.append((f"quality threshold {key}", _fmt(value, 6)))
    for key, value in (result.get("noise") or {}).items():
        rows.append((f"noise model {key}", _fmt(value, 4)))
    choice = result.get("noise_choice") or {}
    if "chosen" in choice:
        rows.append(("noise model chosen", f"{choice['chosen']}: {choice.get('reason', '')}"))
    rows.append(("forms: frame names", f"base {names.base}, flange {names.flange}, camera {names.camera}"))
    rows.append(("result hecal version", result.get("hecal_version", "")))
    return _kv_table(rows)


def render_report(result: dict, metadata: dict, records: list[dict], names: FrameNames = FrameNames(),
                  title: str = "", images_base: str = "", checks: list[dict] | None = None,
                  check_problems: list[str] | None = None) -> tuple[str, dict, list]:
    """The page as HTML text, the plots ``{key: PNG bytes}`` and the lines saying what was absent.

    Args:
        result: ``result.json`` content; metadata: ``session.yaml`` content; records: the latest
            record of every station, by index (:meth:`Session.latest`).
        names: frame names for the forms.
        title: what the page is about (the session folder).
        images_base: the PNG file stem to name under each figure (``report``).
        checks: the session's checks (:func:`hecal.acquisition.checks.read_checks`): with any, a
            section plots them (:data:`CHECKS_PLOT`) and lists them; check_problems: lines of
            ``checks.jsonl`` that were skipped.
    """
    images, missing = {}, {}
    verification = result.get("verification") or {}
    table = against_n_table(verification)
    if table is not None:
        images["verification-vs-n"] = plot_verification_vs_n(table)
    elif isinstance(verification.get("against_n"), dict) and "error" in verification["against_n"]:
        missing["verification-vs-n"] = (
            f"Verification error against N: not computed ({verification['against_n']['error']}), so it is not plotted.")
    elif "against_n" in verification:
        missing["verification-vs-n"] = (
            "Verification error against N: result.json has verification.against_n, but not in a form this report "
            "reads (rows of N with rotation and translation errors), so it is not plotted.")
    else:
        missing["verification-vs-n"] = (
            "Verification error against N: absent from result.json (no verification.against_n), so it is not "
            "plotted; the prediction error at the held-out stations is below.")
    if verification.get("stations_predicted") and "rotation_mrad" in verification:
        images["verification"] = plot_verification(verification)
    else:
        reason = verification.get("error", "no held-out verification in result.json")
        missing["verification"] = f"Prediction error at the held-out stations: absent ({reason})."
    if result.get("residuals"):
        images["residuals"] = plot_residuals(result)
    else:
        missing["residuals"] = "Per-station residuals: absent from result.json."
    stations = station_layout(result, metadata, records)
    if stations:
        images["layout"] = plot_layout(stations, _target_outline_m(metadata))
    else:
        missing["layout"] = "Station layout: no station has a target pose, nor a robot pose to place it from."
    if records:
        images["quality"] = plot_quality(records, metadata.get("thresholds") or {})
    else:
        missing["quality"] = "Detection quality: the session has no station records."

    checks_section = ""
    if checks:
        key, plot_title = CHECKS_PLOT
        images[key] = plot_checks(checks)
        data = base64.b64encode(images[key]).decode("ascii")
        file_note = f" (also {images_base}-{key}.png)" if images_base else ""
        figure = (f'<figure id="plot-{key}"><img alt="{_e(plot_title)}" src="data:image/png;base64,{data}">'
                  f"<figcaption>{_e(plot_title)}{_e(file_note)}</figcaption></figure>")
        checks_section = (f'<section id="checks"><h2>Checks</h2>{_checks_html(checks, figure, check_problems or [])}'
                          "</section>\n")
    forms = forms_from_result(result, names)
    figures = []
    for key, plot_title in PLOTS.items():
        if key in images:
            data = base64.b64encode(images[key]).decode("ascii")
            file_note = f" (also {images_base}-{key}.png)" if images_base else ""
            lines = _prediction_checks(verification) if key == "verification" else []
            note = "".join(f". {_e(line)}" for line in lines)
            figures.append(f'<figure id="plot-{key}"><img alt="{_e(plot_title)}" src="data:image/png;base64,{data}">'
                           f"<figcaption>{_e(plot_title)}{_e(file_note)}{note}</figcaption></figure>")
        else:
            figures.append(f'<p class="absent" id="absent-{key}">{_e(missing[key])}</p>')
    now = datetime.now(UTC).isoformat(timespec="seconds").replace("+00:00", "Z")
    page = f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="hecal {_e(hecal.__version__)}">
<title>hecal report: {_e(result['frames'])} {_e(title)}</title>
<style>{_CSS}</style>
</head>
<body>
<header>
<h1>Hand-eye calibration: {_e(result['frames'])} ({_e(result.get('setup', ''))})</h1>
<p class="meta">session {_e(title)} &middot; report made {_e(now)} by hecal {_e(hecal.__version__)}</p>
</header>
<section id="verdict"><h2>Verdict</h2>{_verdict_html(result)}</section>
{checks_section}<section id="result"><h2>Result</h2>{_result_html(result)}</section>
<section id="forms"><h2>Ready-to-paste forms</h2>{_forms_html(forms)}</section>
<section id="plots"><h2>Plots</h2>{''.join(figures)}</section>
<section id="stations"><h2>Stations</h2>{_stations_html(records, result)}</section>
<section id="settings"><h2>Settings</h2>{_settings_html(metadata, result, names)}</section>
</body>
</html>
"""
    return page, images, list(missing.values())


def build_report(session_dir, out=None, names: FrameNames = FrameNames(), force: bool = False) -> Report:
    """Write the HTML report of a solved session folder and its plots as PNG next to it.

    Args:
        session_dir: a session folder with ``result.json`` (``hecal handeye`` / ``hecal solve DIR``).
        out: the HTML file (default ``SESSION_DIR/report.html``); the plots go next to it as
            ``<stem>-<plot>.png`` (:data:`PLOTS`).
        names: frame names for the ready-to-paste forms.
        force: replace the page and the plots when they exist.

    Returns:
        A :class:`Report`. Raises :class:`~hecal.errors.BadInputFileError` for a folder that is not
        a solved session, or an output that cannot be written; before anything is drawn, it refuses
        (:func:`~hecal.fileio.check_output_path`) a page or plot that exists without ``force``, and an
        ``out`` other than the default inside the session folder.
    """
    session_dir = Path(session_dir)
    default = session_dir / "report.html"
    with Session.open(session_dir, readonly=True) as session:
        metadata = {"started_utc": session.started_utc, "hecal_version": session.hecal_version, **session.metadata}
        records = list(session.latest().values())
    result = load_result(session_dir)
    out = Path(out) if out is not None else default
    inputs = () if out.resolve() == default.resolve() else [session_dir]  # the default page is the session's own
    check_output_path(out, force, inputs)
    if out.suffix.lower() not in (".html", ".htm"):
        raise BadInputError(f"{out}: the report is an HTML page: give a file name ending .html")
    if not out.parent.is_dir():
        raise BadInputFileError(f"{out.parent}: no such folder for the report: create it or give another -o")
    checks, problems = read_checks(session_dir)
    for key in [*PLOTS, *([CHECKS_PLOT[0]] if checks else [])]:
        check_output_path(out.with_name(f"{out.stem}-{key}.png"), force, inputs)
    page, images, absent = render_report(result, metadata, records, names, str(session_dir), out.stem, checks,
                                         problems)
    report = Report(out, {}, absent)
    try:
        for key, data in images.items():
            path = out.with_name(f"{out.stem}-{key}.png")
            path.write_bytes(data)
            report.png_paths[key] = path
        out.write_text(page, encoding="utf-8")
    except OSError as exc:
        raise BadInputFileError(f"{out}: cannot write the report ({exc.strerror or exc}): give -o FILE in a folder "
                                "you can write") from None
    return report


__all__ = ["CHECKS_PLOT", "PLOTS", "Report", "against_n_table", "build_report", "load_result", "render_report",
           "station_layout"]
