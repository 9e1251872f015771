"""The seed study's coupled cases (issue 10): case files, analysis, small physics checks.

The full-size runs are ``benchmarks/seed_cases.py``; here: the case files are what the
script generates and load as valid cases, the correlations match their published
values, the confinement extrapolation recovers a known unbounded value, and a small
Stokes-regime upflow point matches the periodic-array drag of Zick & Homsy.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import seed_cases as sc  # noqa: E402

from lbdem import references as ref  # noqa: E402


def test_morrison_and_schiller_naumann_values():
    # creeping flow limit 24/Re; Morrison ~11 % below Schiller-Naumann at Re 1-5
    assert ref.cd_morrison(1e-3) == pytest.approx(24e3, rel=1e-3)
    assert ref.cd_schiller_naumann(1.0) == pytest.approx(27.6)
    for Re in (1.0, 2.0, 5.0):
        assert 0.85 < ref.cd_morrison(Re) / ref.cd_schiller_naumann(Re) < 0.95
    # standard drag curve at Re 100 (C_d ~ 1.09) and 200 (~0.77)
    assert ref.cd_morrison(100.0) == pytest.approx(1.09, rel=0.05)
    assert ref.cd_morrison(200.0) == pytest.approx(0.77, rel=0.05)


def test_holzer_sommerfeld_sphere_limit_and_cylinder_factors():
    # phi = phi_perp = 1 reduces to a sphere correlation within a few % of Schiller-Naumann
    for Re in (1.0, 20.0, 200.0):
        assert ref.cd_holzer_sommerfeld(Re, 1.0, 1.0) == pytest.approx(ref.cd_schiller_naumann(Re), rel=0.15)
    dv, phi, pp = ref.cylinder_shape_factors(1.0, 4.0, broadside=True)
    assert dv == pytest.approx(6.0 ** (1.0 / 3.0), rel=1e-12)  # (6 V / pi)^(1/3), V = pi D^2 L / 4
    assert phi == pytest.approx(0.7338, abs=1e-3)  # sphericity of an L/D = 4 cylinder
    assert pp == pytest.approx(math.pi * dv * dv / 16.0, rel=1e-12)
    # broadside falls slower than end-on
    u_b = sc.cylinder_settling_speed(0.01, 0.04, 2000.0, 1000.0, 0.15, broadside=True)
    u_e = sc.cylinder_settling_speed(0.01, 0.04, 2000.0, 1000.0, 0.15, broadside=False)
    assert u_b < u_e


def test_confinement_fit_recovers_unbounded_value():
    r_inf, k = 1.02, 1.7
    pw = {"d": 10, "W": 60, "r_M": r_inf / (1 - k * 10 / 60)}
    p2 = {"d": 10, "W": 120, "r_M": r_inf / (1 - k * 10 / 120)}
    a, kk = sc.confinement_fit(pw, p2)
    assert a == pytest.approx(r_inf, rel=1e-12)
    assert kk == pytest.approx(k, rel=1e-12)
    # interpolation in ln Re between anchors, constant outside; streamwise factor above Re 20
    ks = [(1.0, 2.0), (20.0, 1.0), (200.0, 0.5)]
    assert sc.correction(0.25, 10, 60, ks, None) == pytest.approx(1 / (1 - 2.0 / 6))
    assert sc.correction(math.sqrt(20.0), 10, 60, ks, None) == pytest.approx(1 / (1 - 1.5 / 6))
    S = [(20.0, 1.05), (200.0, 1.1)]  # streamwise factors, S = 1 at Re 1
    assert sc.correction(200.0, 10, 60, ks, S) == pytest.approx(1.1 / (1 - 0.5 / 6))
    s10 = 1.0 + 0.05 * math.log(10.0) / math.log(20.0)
    assert sc.correction(10.0, 10, 60, ks, S) == pytest.approx(s10 / (1 - sc._interp_lnre(10.0, ks) / 6))
    assert sc.correction(0.5, 10, 60, ks, S) == pytest.approx(1 / (1 - 2.0 / 6))


def test_unconverged_anchor_is_not_fitted():
    # the two-width extrapolation amplifies an anchor's error: 0.3 % left in r at W = 120
    # moves r_inf by 0.55 % and k by 2.8 %, so such a point must not anchor the fit
    r_inf, k = 1.02, 1.0
    pw = {"d": 10, "W": 60, "r_M": r_inf / (1 - k * 10 / 60)}
    p2 = {"d": 10, "W": 120, "r_M": 1.003 * r_inf / (1 - k * 10 / 120)}
    a, kk = sc.confinement_fit(pw, p2)
    assert abs(a / r_inf - 1) > 1.5 * 0.003 and abs(kk / k - 1) > 0.02
    assert sc.anchor_converged({"converged": True, "drift": 0.0})
    assert sc.anchor_converged({"converged": False, "drift": 0.5 * sc.ANCHOR_DRIFT})
    assert not sc.anchor_converged({"converged": False, "drift": 0.003})
    assert not sc.anchor_converged({"converged": False, "drift": float("nan")})


def test_aitken_tail():
    v = [10.0 + 0.5 ** n for n in range(3)]  # 11, 10.5, 10.25 -> 10
    tail, ok = sc._aitken(v)
    assert ok and v[-1] + tail == pytest.approx(10.0)
    assert not sc._aitken([1.0, 2.0, 1.5])[1]  # oscillating: no extrapolation


def test_case_files_are_the_generated_cases_and_load(tmp_path):
    import warnings

    import yaml

    from lbdem.coupling.case import load_case

    files = sc.case_files()
    assert {f"sphere_upflow_{sc._name(Re)}.yaml" for Re in sc.RE_POINTS} <= set(files)
    assert {f"cylinder_{r}_paper.yaml" for r in sc.CYL_RELEASES} <= set(files)
    for name, (_hdr, d) in files.items():
        path = sc.CASES / name
        assert path.is_file(), f"{name}: run `python3 benchmarks/seed_cases.py cases`"
        assert yaml.safe_load(path.read_text()) == d, f"{name} differs from seed_cases.case_files()"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            case = load_case(path)
        if name.startswith("sphere_upflow"):
            n = 20 if name.endswith("_paper.yaml") else 10
            assert case.domain.shape_xyz == (6 * n, 6 * n, 25 * n)
            assert case.particles[0].diameter / case.domain.voxel_size == pytest.approx(n)
            assert case.fluid.body_force[2] > 0 and case.domain.periodic == (True, True, True)
        else:
            D = case.particles[0].diameter / case.domain.voxel_size
            assert D >= 10 and case.particles[0].length == pytest.approx(4 * case.particles[0].diameter)
            nx, ny, _ = case.domain.shape_xyz
            assert nx >= 8 * D and ny >= 8 * D
            assert case.domain.boundary == ("wall", "wall", "periodic")
            # Re on D and the correlation's settling speed in 5..50, density ratio in 1.5..2.5
            U = sc.cylinder_settling_speed(case.particles[0].diameter, case.particles[0].length,
                                           case.particles[0].density, case.fluid.density, case.fluid.viscosity)
            Re = case.fluid.density * U * case.particles[0].diameter / case.fluid.viscosity
            assert 5 <= Re <= 50
            assert 1.5 <= case.particles[0].density / case.fluid.density <= 2.5


def test_axis_angle_from_horizontal():
    for ang in (0.0, 2.0, 45.0, 90.0):  # axis from vertical, about lab x
        h = math.radians(ang) / 2
        q = np.array([[math.cos(h), math.sin(h), 0.0, 0.0]])
        assert sc.axis_angle_from_horizontal(q)[0] == pytest.approx(90.0 - ang, abs=1e-9)


@pytest.mark.slow
def test_stokes_upflow_point_matches_zick_homsy():
    """A low-Re upflow point in a cubic periodic cell is a simple cubic array: its drag
    F_D / (3 pi mu d U) (F_D = F_z + f V_p, U superficial) is Zick & Homsy's K."""
    d, L = 8, 24
    p = sc.run_drag_point(0.05, d, L, L, tol=1e-3, max_steps=6000)
    c = math.pi / 6 * d ** 3 / L ** 3
    K = ref.zick_homsy_K_interpolated(c)
    assert p["Re"] == pytest.approx(0.05, rel=0.1)
    # staircase sphere with half-way links: a few % (coupling.md states the engine's value)
    assert p["F_stokes"] == pytest.approx(K, rel=0.07)
    # steady: the body force on the fluid is all transmitted to the sphere
    assert abs(p["balance"]) < 0.01


def test_cores_used_reads_the_last_time_line_of_a_pack_log(tmp_path):
    log = tmp_path / "fluid_s2.log"
    assert sc._cores_used(log, "fluid s2") == "-"
    log.write_text("pack fluid: step 1\nfluid s2 100.0 s wall 90.0 s user 10 kB\n"
                   "fluid s2 3600.00 s wall 6300.00 s user 3143172 kB\nfluid s20 1 s wall 9 s user\n")
    assert sc._cores_used(log, "fluid s2") == "1.75 (6300 / 3600 s)"


def test_drag_point_in_two_pieces_equals_one_run(tmp_path):
    """A drag point stopped at a step cap keeps its restart file; rerun with a larger cap it
    goes on from there and gives the same windows as one uninterrupted run."""
    kw = dict(tol=1e-9, window=200)
    one = sc.run_drag_point(0.5, 6, 18, 18, max_steps=800, **kw)
    ck = tmp_path / "p.ckpt.h5"
    first = sc.run_drag_point(0.5, 6, 18, 18, max_steps=400, checkpoint=ck, checkpoint_every=0.0, **kw)
    assert ck.exists() and first["steps"] == 400 and not first["converged"]
    second = sc.run_drag_point(0.5, 6, 18, 18, max_steps=800, checkpoint=ck, **kw)
    assert second["steps"] == 800
    np.testing.assert_allclose(np.asarray(second["windows"]), np.asarray(one["windows"]), rtol=1e-12)
    assert len(second["windows"]) == 4
    assert second["cd"] == pytest.approx(one["cd"], rel=1e-12)
    # a restart file written for another box is refused, not silently continued
    from lbdem.errors import ParameterError

    with pytest.raises(ParameterError, match="another case"):
        sc.run_drag_point(0.5, 6, 18, 24, max_steps=800, checkpoint=ck, **kw)


def test_cylinder_released_at_45_degrees_turns_towards_broadside_within_one_diameter():
    """L/D = 4 cylinder at finite Re (coarse: D = 6 voxels, Re ~ 10, box 5 D wide, 15 D
    tall): the fluid torque turns a 45-degree release towards broadside (axis towards
    horizontal) within the first diameter of settling; a horizontal release keeps its
    orientation over that time."""
    from lbdem.coupling.case import case_from_dict
    from lbdem.coupling.engine import CoupledSimulation

    out = {}
    for rel in ("tilt45", "horizontal"):
        cd = sc.cylinder_case(rel, D=6, width=5, height=15, tau=0.6)
        sim = CoupledSimulation(case_from_dict(cd), progress=False, threads=1)
        z0 = sim.X[0, 2]
        D = cd["particles"][0]["diameter"]
        a0 = sc.axis_angle_from_horizontal(sim.Q)[0]
        while z0 - sim.X[0, 2] < D and sim.steps < 3000:
            sim.step(20)
        assert z0 - sim.X[0, 2] >= D, "did not settle one diameter"
        out[rel] = (a0, sc.axis_angle_from_horizontal(sim.Q)[0], sim)
    a0, a1, sim = out["tilt45"]
    assert a0 == pytest.approx(45.0, abs=1e-9)
    assert a1 < a0 - 0.5, (a0, a1)  # towards broadside (0 = horizontal)
    assert sim.V[0, 2] < 0  # settling
    h0, h1, _ = out["horizontal"]
    assert h0 == pytest.approx(0.0, abs=1e-9) and h1 < 0.5
