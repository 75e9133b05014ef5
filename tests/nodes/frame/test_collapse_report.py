import numpy as np
import pytest

from fabflow.nodes.errors import KernelError
from fabflow.nodes.frame import nodes as N
from fabflow.nodes.frame.collapse import collapse_load
from fabflow.nodes.frame.types import cantilever, stool_unit

D = 0.0045
A = np.pi * D**2 / 4
SY = 500e6
E = 210e9


def test_tension_collapse_is_yield():
    f = cantilever(0.1, 2, diameter=D, tip_load=(100.0, 0, 0, 0, 0, 0))
    for crit in ("axial", "combined"):  # pure tension: both criteria agree, nothing buckles
        c = collapse_load(f, criterion=crit)
        assert c.mode == "yield" and c.criterion == crit
        assert np.isclose(c.load, SY * A, rtol=1e-10)
        assert c.factor_global_buckling == float("inf")
    c = collapse_load(f)
    assert c.mode == "yield"
    assert np.isclose(c.load, SY * A, rtol=1e-10)
    assert np.isclose(c.factor, SY * A / 100.0, rtol=1e-10)


@pytest.mark.parametrize("L", [0.05, 0.3])
def test_compression_collapse_is_min_of_yield_and_buckling(L):
    f = cantilever(L, 1, diameter=D, tip_load=(-100.0, 0, 0, 0, 0, 0))
    c = collapse_load(f, K=1.2, criterion="axial")
    scr = np.pi**2 * E * (A / (4 * np.pi)) / (1.2 * L) ** 2
    assert np.isclose(c.load, min(SY, scr) * A, rtol=1e-10)
    assert c.mode == ("buckling" if scr < SY else "yield")
    # combined: the same member factors; the one-element cantilever also buckles globally at
    # about π²EI/(4L²) (consistent K_g, one element: +0.75 %), below the K = 1.2 member limit
    cc = collapse_load(f, K=1.2)
    assert np.isclose(cc.factor_axial, c.factor, rtol=1e-12)
    assert np.isclose(cc.factor_member_buckling * 100.0, scr * A, rtol=1e-10)
    assert np.isclose(cc.factor_yield * 100.0, SY * A, rtol=1e-10)
    pg = np.pi**2 * E * (A**2 / (4 * np.pi)) / (4 * L**2)
    assert cc.factor_global_buckling * 100.0 == pytest.approx(pg, rel=0.01)
    assert cc.factor == min(cc.factor_yield, cc.factor_member_buckling,
                            cc.factor_global_buckling)
    assert cc.mode == ("global_buckling" if pg < SY * A else "yield")


def test_collapse_needs_loads():
    with pytest.raises(KernelError, match="design load"):
        collapse_load(cantilever().replace(loads=None))


def test_report_node_before_after():
    f = stool_unit(3, 4)
    opt = N.optimize(f, max_iter=20)
    rep = N.report(f, opt.frame, opt.report)
    fig = rep.figures
    for key in ("weight_kg", "bars", "max_stress_ratio", "compliance", "collapse_load_N"):
        assert f"{key}_before" in fig and f"{key}_after" in fig
    assert fig["ipopt_iterations"] > 0 and fig["time_s"] > 0
    assert fig["fabricable"] == opt.report.figures["fabricable"]
    assert rep.table[0] == ["figure", "before", "after"]
    assert isinstance(fig["violations_after"], dict)


def test_nodes_are_registered():
    names = {"frame.analyze", "frame.check", "frame.optimize", "frame.collapse_load",
             "frame.report", "frame.example"}
    specs = {getattr(N, a).__fabflow_node__.name for a in dir(N)
             if hasattr(getattr(N, a), "__fabflow_node__")}
    assert names <= specs
    c = N.collapse_load(N.example(shape="cantilever", load=10.0), criterion="axial")
    assert c.mode == "none" and c.load == float("inf")  # pure bending: no axial stress
    c = N.collapse_load(N.example(shape="portal", load=10.0), criterion="axial")
    assert 0 < c.load < float("inf") and c.mode == "buckling"  # the beam is compressed
    # combined: the cantilever yields in bending, M = F l at the root, σ = M/W
    f = N.example(shape="cantilever", load=10.0)
    c = N.collapse_load(f)
    d = float(f.diameter[0])
    Lc = float(np.linalg.norm(f.nodes[-1] - f.nodes[0]))
    assert c.mode == "yield" and c.critical_bar == 0
    assert c.load == pytest.approx(SY * np.pi * d**3 / 32 / Lc, rel=1e-9)
    assert c.load_axial == float("inf") and c.mode_axial == "none"
