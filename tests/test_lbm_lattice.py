"""D3Q19 tables, the method description and the generated collision code."""

import numpy as np
import pytest

from lbdem.errors import ParameterError
from lbdem.lbm import Method, lattice, method


def test_d3q19_isotropy():
    dev = lattice.check_tables()
    assert max(dev.values()) < 1e-15
    assert lattice.C.shape == (19, 3) and len(set(map(tuple, lattice.C))) == 19
    assert np.all(lattice.OPP[lattice.OPP] == np.arange(19))


def test_generated_collision_is_up_to_date():
    """kernels.py holds exactly what method.collision_source generates."""
    p = method.kernels_path()
    text = p.read_text()
    assert text.count(method.BEGIN) == 5  # even: vectors + tail; odd: all-run vectors, others, tail
    assert method.expand_template(text) == text


def test_trt_magic_and_viscosity():
    m = Method("trt", tau=0.8, magic=3 / 16)
    lam = (1 / m.omega_plus - 0.5) * (1 / m.omega_minus - 0.5)
    assert lam == pytest.approx(3 / 16, rel=1e-14)
    assert m.nu == pytest.approx(0.1)
    b = Method("bgk", tau=0.8)
    assert b.omega_minus == b.omega_plus


@pytest.mark.parametrize("tau", [0.5, 0.3, -1.0, float("nan")])
def test_tau_at_or_below_half_refused(tau):
    with pytest.raises(ParameterError, match="tau"):
        Method("trt", tau=tau)


def test_unknown_collision_refused():
    with pytest.raises(ParameterError, match="collision"):
        Method("mrt", tau=1.0)
