"""The HTML validation report collects results and compares them with references."""

import json

import numpy as np
import pytest

from lbdem.analysis import porosity_profiles
from lbdem.io import write_netcdf
from lbdem.references import kozeny_carman
from lbdem.report import build_report, collect


def test_report_compares_k_with_kozeny_carman(tmp_path):
    rng = np.random.default_rng(1)
    pore = rng.random((30, 20, 20)) < 0.4
    d = 1e-3
    prof = porosity_profiles(pore, 1e-4, grain_diameter=d)
    write_netcdf(prof, tmp_path / "profile_xmt.nc")
    por = prof.attrs["mean_porosity"]
    k = 1.1 * kozeny_carman(d, por)
    (tmp_path / "k_xmt.json").write_text(json.dumps({"k_m2": k, "k_darcy": k / 9.869233e-13,
                                                     "converged": True, "steps": 1000,
                                                     "wall_time_s": 1.0, "mlups": 10.0,
                                                     "warnings": []}))
    (tmp_path / "benchmarks").mkdir()
    (tmp_path / "benchmarks" / "segment.tsv").write_text("s\th:m:s\n12.5\t0:00:12\n")
    data = collect(tmp_path)
    assert data["timings"]["segment"] == pytest.approx(12.5)
    out = build_report(tmp_path, tmp_path / "report.html")
    text = out.read_text()
    assert "1.100" in text  # k / k_KC
    assert f"{por:.4f}" in text
    assert "data:image/png;base64" in text
