"""``hecal simulate``: a noisy synthetic station set with a known answer, as a hecal CSV.

:func:`run_simulate` is the plain function behind it. The stations look at the target from random
views (tilts up to 35 deg, 0.3-0.6 m away) or from Tsai & Lenz's ring; noise is Tsai & Lenz's
(``hecal.geometry.noise.TSAI_LENZ_NOISE``) times ``noise_scale``. The true transform is printed and written
as ``#`` comment lines at the top of the CSV, which the reader skips.
"""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from hecal.cli._app import ForceOption, Setup, SetupOption, app
from hecal.cli._output import handle_errors, stdout_console
from hecal.errors import BadInputError
from hecal.geometry.setups import EYE_IN_HAND, FRAMES

if TYPE_CHECKING:
    from hecal.fakes.synthetic import SyntheticStations


#: The most stations ``hecal simulate`` writes: ``hecal solve`` takes about a minute on this many.
MAX_SIMULATED_STATIONS = 10_000
#: From this many stations on, a line says the set is being made before it is (a few seconds).
PROGRESS_STATIONS = 1_000


class Layout(str, Enum):
    random = "random"
    ring = "ring"


def run_simulate(output, stations: int = 12, setup: str = EYE_IN_HAND, seed: int = 0,
                 layout: str = "random", noise_scale: float = 1.0,
                 tilt_deg: float = 30.0, force: bool = False, on_step=None) -> SyntheticStations:
    """Write a synthetic station set to ``output`` (hecal CSV) and return it with its truth; an
    existing ``output`` is replaced only with ``force``. ``on_step(line)`` is told before a set of
    :data:`PROGRESS_STATIONS` or more is made."""
    import numpy as np

    from hecal.calibration.posefiles import write_pose_csv
    from hecal.fakes.synthetic import random_stations, tsai_lenz_ring
    from hecal.fileio import check_output_path
    from hecal.geometry.noise import TSAI_LENZ_NOISE
    from hecal.geometry.se3 import pose_vector_from_transform

    check_output_path(output, force)
    if not 3 <= stations <= MAX_SIMULATED_STATIONS:
        raise BadInputError(f"--stations {stations}: a calibration needs at least 3 stations, and hecal simulate "
                            f"writes at most {MAX_SIMULATED_STATIONS} (hecal solve takes about a minute on that many)")
    if not np.isfinite(noise_scale) or noise_scale < 0:
        raise BadInputError(f"--noise-scale {noise_scale} must be a number >= 0")
    noise = TSAI_LENZ_NOISE.scaled(noise_scale)
    if on_step is not None and stations >= PROGRESS_STATIONS:
        on_step(f"simulating {stations} stations into {output} (a few seconds) ...")
    if layout == "ring":
        sim = tsai_lenz_ring(stations, np.radians(tilt_deg), noise, rng=seed, setup=setup)
    else:
        sim = random_stations(stations, setup=setup, noise=noise, rng=seed)
    path = write_pose_csv(output, sim.gripper2base, sim.target2cam,
                          [f"s{i:02d}" for i in range(stations)])
    x_name, y_name, _ = FRAMES[setup]
    comment = (
        f"# hecal simulate: {stations} stations, {setup}, layout {layout}, seed {seed}, "
        f"noise {noise_scale:g} x Tsai & Lenz\n"
        f"# truth {x_name} (x_m,y_m,z_m,rx_rad,ry_rad,rz_rad): "
        + ",".join(f"{v:.9f}" for v in pose_vector_from_transform(sim.truth)) + "\n"
        f"# truth {y_name} (x_m,y_m,z_m,rx_rad,ry_rad,rz_rad): "
        + ",".join(f"{v:.9f}" for v in pose_vector_from_transform(sim.fixed)) + "\n"
    )
    path.write_text(comment + path.read_text(encoding="utf-8"), encoding="utf-8")
    return sim


@app.command("simulate")
@handle_errors
def simulate_command(
    output: Annotated[Path, typer.Option("--output", "-o", help="CSV file to write.")],
    stations: Annotated[int, typer.Option("--stations", "-n", help="Number of stations.")] = 12,
    setup: SetupOption = Setup.eye_in_hand,
    seed: Annotated[int, typer.Option("--seed", help="Random seed (same seed, same file).")] = 0,
    layout: Annotated[Layout, typer.Option("--layout", help="random views or Tsai & Lenz's ring.")] = Layout.random,
    noise_scale: Annotated[
        float, typer.Option("--noise-scale", help="Multiple of Tsai & Lenz's noise (0: noise-free).")
    ] = 1.0,
    force: ForceOption = False,
) -> None:
    """Write a noisy synthetic station set with a known answer (try: hecal solve FILE)."""
    from hecal.geometry.se3 import pose_vector_from_transform

    console = stdout_console()
    sim = run_simulate(output, stations, setup.value, seed, layout.value, noise_scale, force=force,
                       on_step=console.print)
    x_name = FRAMES[setup.value][0]
    t_mm = sim.truth[:3, 3] * 1e3
    console.print(f"wrote {stations} stations ({setup.value}) to {output}")
    console.print(
        f"true {x_name}: translation (mm) ({t_mm[0]:.2f}, {t_mm[1]:.2f}, {t_mm[2]:.2f}), "
        "rotation vector (rad) ({:.4f}, {:.4f}, {:.4f})".format(*pose_vector_from_transform(sim.truth)[3:])
    )
    console.print(f"solve it: hecal solve {output}" + (f" --setup {setup.value}" if setup.value != EYE_IN_HAND else ""))
