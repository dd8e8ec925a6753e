"""The held-out consistency test, the camera/robot scale check and the final verdict."""

import numpy as np
import pytest

from hecal.calibration.consistency import ALPHA, TOLERANCE, discrepancy_test, error_size_test
from hecal.calibration.scale import estimate_scale
from hecal.calibration.solvers.ml import refine_ml
from hecal.calibration.verdict import CHECK, FAIL, PASS, final_verdict
from hecal.fakes.synthetic import random_stations
from hecal.geometry.noise import NoiseModel


def _gaussian(n, scale, rng):
    """Discrepancies (n, 6) drawn ``scale`` times as wide as their stated covariances (n, 6, 6)."""
    a = rng.normal(size=(n, 6, 6)) * 1e-4
    covariance = a @ np.swapaxes(a, 1, 2) + np.eye(6) * 1e-9
    e = np.einsum("nij,nj->ni", np.linalg.cholesky(covariance), rng.normal(size=(n, 6))) * scale
    return e, covariance


def test_consistent_discrepancies_pass_at_the_stated_rate_and_faulty_ones_fail():
    rng = np.random.default_rng(0)
    verdicts = [discrepancy_test(*_gaussian(12, 1.0, rng), "k-fold").verdict for _ in range(300)]
    assert verdicts.count("pass") == 300  # within the tolerance a consistent cell never alarms
    ratios = [discrepancy_test(*_gaussian(12, 1.0, rng), "k-fold").ratio for _ in range(50)]
    assert 0.85 < np.mean(ratios) < 1.15  # T / dof is about 1 when the model is right
    errors_at_the_tolerance = [discrepancy_test(*_gaussian(12, TOLERANCE, rng), "k-fold").p_value < ALPHA
                               for _ in range(300)]
    assert np.mean(errors_at_the_tolerance) < 0.03  # the false-alarm rate holds up to the tolerance
    assert discrepancy_test(*_gaussian(12, 5.0, rng), "k-fold").verdict == "fail"


def test_one_bad_station_is_named_and_the_others_are_not():
    rng = np.random.default_rng(1)
    e, covariance = _gaussian(12, 1.0, rng)
    e[7] *= 40
    test = discrepancy_test(e, covariance, "k-fold")
    outliers = test.outliers([f"s{k}" for k in range(12)])
    assert list(outliers) == [7] and outliers[7].startswith("station s7: held out")
    assert discrepancy_test(*_gaussian(12, 1.0, rng), "k-fold").outliers() == {}


def test_error_sizes_alone_and_non_finite_stations_left_out():
    rng = np.random.default_rng(2)
    rot, trans = np.abs(rng.normal(size=10)), np.abs(rng.normal(size=10))
    test = error_size_test(np.r_[rot, np.nan], np.r_[trans, 1.0], np.ones(11), np.ones(11), "leave-one-out")
    assert test.dof == 60 and test.verdict == "pass"
    assert error_size_test(rot * 20, trans * 20, np.ones(10), np.ones(10), "k-fold").verdict == "fail"


@pytest.mark.parametrize("setup", ["eye-in-hand", "eye-to-hand"])
@pytest.mark.parametrize("factor", [1.0, 1.02, 0.99])
def test_the_scale_of_the_camera_against_the_robot_is_measured(setup, factor):
    noise = NoiseModel(2e-4, 5e-5, 3e-4, 3e-5)
    stations = random_stations(12, setup, noise, rng=3)
    scaled = stations.target2cam.copy()
    scaled[:, :3, 3] *= factor  # a focal length or a square size off by the same factor
    solved = refine_ml(stations.gripper2base, scaled, setup, stations.truth)
    check = estimate_scale(stations.gripper2base, scaled, setup, solved.transform, solved.fixed, solved.noise)
    assert abs(check.scale - factor) < 4 * check.std + 1e-4 and check.std < 2e-3
    assert check.off == (factor != 1.0)
    if factor > 1:
        assert "focal length is about 2.0 % too long" in check.line()
    elif factor < 1:
        assert "1.0 % too short" in check.line() and "squares are 1.0 % smaller" in check.line()


def _result(verdict="pass", scale_off=False, p=0.5):
    return {"verification": {"consistency": {"ratio": 1.1, "rms_rotation_mrad": 0.2, "rms_translation_mm": 0.05,
                                             "predicted_rms_rotation_mrad": 0.2, "predicted_rms_translation_mm": 0.05,
                                             "p_value": p, "verdict": verdict, "alpha": ALPHA}},
            "scale": {"off": scale_off, "line": "scale camera/robot 1.01000 +- 0.00010: ..."}}


def test_the_final_verdict_is_one_word_with_its_figures_and_the_next_commands():
    ok = final_verdict(_result(), ["hecal report D"])
    assert ok["word"] == PASS and ok["line"].startswith("PASS: held-out stations 0.20 mrad")
    assert ok["line"].endswith("next: hecal report D")
    assert final_verdict(_result("check", p=0.003))["word"] == CHECK
    assert final_verdict(_result(scale_off=True))["word"] == CHECK
    assert final_verdict(_result("fail", p=1e-9))["word"] == FAIL
    assert final_verdict({"verification": {"error": "5 stations are too few"}})["word"] == CHECK


def test_a_robot_noise_no_arm_has_is_a_check_naming_it():
    result = _result()
    result["noise"] = {"estimated": True, "robot_rotation_rad": 1e-3, "robot_translation_m": 1e-3}
    assert final_verdict(result)["word"] == PASS  # a UR-class arm's absolute accuracy
    result["noise"] = {"estimated": True, "robot_rotation_rad": 15e-3, "robot_translation_m": 11e-3}
    verdict = final_verdict(result)
    assert verdict["word"] == CHECK and "robot noise the solve had to assume (15.00 mrad, 11.00 mm" in verdict["line"]
    result["noise"] = {"estimated": True, "after_arm_error": True, "robot_rotation_rad": 1e-4,
                       "robot_translation_m": 6e-4}  # far more than it repeats to once corrected
    assert final_verdict(result)["word"] == CHECK
    result["noise"]["estimated"] = False  # a noise model the user gave is theirs
    assert final_verdict(result)["word"] == PASS


def test_an_arm_error_not_used_still_holds_its_fit_to_what_a_modelled_arm_repeats_to():
    result = _result()
    after = {"rotation_rad": 5e-5, "translation_m": 3e-5}  # a consistent cell: tens of micrometres
    result["arm_error"] = {"used": False, "robot_noise_after": after}
    assert final_verdict(result)["word"] == PASS
    result["arm_error"]["robot_noise_after"] = {"rotation_rad": 8e-4, "translation_m": 4.5e-4}  # a board bumped
    verdict = final_verdict(result)
    assert verdict["word"] == CHECK
    assert "with the arm's kinematic error modelled, the robot noise these stations need (0.80 mrad, 0.45 mm" in (
        verdict["line"])
    result["arm_error"]["used"] = True  # then the answer's own noise is the corrected one, checked as such
    assert final_verdict(result)["word"] == PASS


def test_a_board_bumped_mid_run_is_a_check_on_the_simulated_cell(tmp_path):
    from hecal.fakes import cell as sim
    from hecal.jobs.handeye import run_handeye

    sim.reset_cells()
    run = run_handeye(tmp_path / "s", robot="sim://?setup=eye-in-hand&seed=0&bump=target:1mm,2mrad@6",
                      stations=12, dry_run=True, seed=0)
    sim.reset_cells()
    verdict = run.result["verdict"]
    assert verdict["word"] != PASS and "something else varies between stations" in verdict["line"], verdict["line"]


def test_the_chi_square_tail_is_scipys():
    from scipy.stats import chi2

    from hecal.calibration.consistency import chi2_sf

    for dof in (6, 48, 180):
        values = np.array([0.0, 0.5 * dof, dof, 2.0 * dof, 6.0 * dof])
        np.testing.assert_allclose(chi2_sf(values, dof), chi2.sf(values, dof), rtol=1e-10, atol=1e-300)
