"""hecal.calibration.mismatch: poses no noise explains are diagnosed with their fix; real data is not."""

from __future__ import annotations

import pytest
from _data import DATA

from hecal.calibration.mismatch import diagnose_mismatch, require_consistent, setup_hint
from hecal.calibration.pipeline import calibrate
from hecal.calibration.posefiles import load_pose_pairs
from hecal.errors import BadInputError, InconsistentPosesError
from hecal.fakes.synthetic import random_stations
from hecal.geometry.noise import TSAI_LENZ_NOISE
from hecal.geometry.se3 import invert

MOVEIT = DATA / "moveit-eye-to-hand" / "pose_samples.json"


@pytest.fixture(scope="module")
def moveit():
    pairs = load_pose_pairs(MOVEIT)
    return pairs.gripper2base, pairs.target2cam


def diagnosis(g, c, setup):
    """The diagnosis after the full solve, on the stations it used (as the commands run it)."""
    result = calibrate(g, c, setup=setup)
    used = result.stations_used
    return diagnose_mismatch(g[used], c[used], setup, result)


def scaled(a2b, factor):
    out = a2b.copy()
    out[:, :3, 3] *= factor
    return out


def test_real_moveit_poses_fit(moveit):
    assert diagnosis(*moveit, "eye-to-hand") is None


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
def test_simulated_noisy_stations_fit(setup):
    # Tsai & Lenz's noise, ten times over: still far from a convention error
    for seed in range(3):
        st = random_stations(12, setup=setup, noise=TSAI_LENZ_NOISE.scaled(10.0), rng=seed)
        assert diagnosis(st.gripper2base, st.target2cam, setup) is None


def test_wrong_setup_names_the_other_setup_and_an_inverted_side(moveit):
    message = diagnosis(*moveit, "eye-in-hand")
    assert message.startswith("these poses do not fit together as eye-in-hand")
    assert "far above any camera's or robot's noise" in message
    assert "did you mean --setup eye-to-hand?" in message and "cam2target" in message


def test_inverted_target_poses_are_named(moveit):
    g, c = moveit
    message = diagnosis(g, invert(c), "eye-to-hand")
    assert "one side is inverted: cam2target given as target2cam" in message


def test_zero_target_translations_are_named(moveit):
    g, c = moveit
    message = diagnosis(g, scaled(c, 0.0), "eye-to-hand")
    assert "every target2cam translation is zero" in message


@pytest.mark.parametrize("side", ["target2cam", "gripper2base"])
def test_one_side_in_the_wrong_unit_is_named_with_the_invariants(moveit, side):
    g, c = moveit
    short = (g, scaled(c, 1e-3)) if side == "target2cam" else (scaled(g, 1e-3), c)
    message = diagnosis(*short, "eye-to-hand")
    assert f"the {side} translations look 1000 times too short" in message
    assert "motions break Chen's invariants theta_A = theta_B, d_A = d_B" in message


def test_no_simple_fix_says_what_to_check(moveit):
    g, c = moveit
    message = diagnosis(scaled(g, 10.0), c, "eye-to-hand")
    assert "do not fit together" in message and "check that gripper2base is the flange pose" in message


def test_require_consistent_refuses_unless_forced():
    warnings = []
    with pytest.raises(InconsistentPosesError, match="pass --force to solve anyway") as info:
        require_consistent("these poses do not fit", False, warnings)
    assert isinstance(info.value, BadInputError) and info.value.exit_code == 2
    require_consistent("these poses do not fit", True, warnings)
    assert warnings == ["these poses do not fit"]
    require_consistent(None, False, warnings)
    assert warnings == ["these poses do not fit"]


def test_setup_hint_only_when_the_other_setup_fits_far_better(moveit):
    assert setup_hint(*moveit, "eye-to-hand") is None
    assert "did you mean --setup eye-to-hand?" in setup_hint(*moveit, "eye-in-hand")
