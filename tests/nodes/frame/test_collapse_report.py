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


def _scaled_to(frame, factor: float, criterion: str):
    """The frame with its loads scaled so that its collapse factor is ``factor``."""
    f0 = collapse_load(frame, criterion=criterion).factor
    # the combined yield factor is nonlinear in the load (amplification): iterate the scale
    s = f0 / factor
    for _ in range(30):
        g = frame.replace(loads=frame.loads * s)
        f = collapse_load(g, criterion=criterion).factor
        if abs(f / factor - 1) < 1e-9:
            break
        s *= f / factor
    return g


def _portal():
    from fabflow.nodes.frame.types import portal

    return portal(H=1000.0, n=4)


def _clamped_bar():
    """A bar clamped at both ends, pushed along its axis at its middle node: its compressed
    elements buckle one by one (K = 1.2) before the whole does."""
    f = cantilever(0.3, 4, diameter=D)
    sup = f.supports.copy()
    sup[-1] = sup[0]
    loads = np.zeros_like(f.loads)
    loads[2, 0] = -100.0
    return f.replace(supports=sup, loads=loads)


_FRAMES = {"portal": _portal, "stool_unit": lambda: stool_unit(3, 4),
           "clamped_bar": _clamped_bar,
           "column": lambda: cantilever(0.3, 4, diameter=D, tip_load=(-100.0, 0, 0, 0, 0, 0)),
           "bent_cantilever": lambda: cantilever(0.3, 4, diameter=D,
                                                 tip_load=(0, 0, -20.0, 0, 0, 0))}


# the axial criterion sees no stress in a cantilever bent by a tip load: not a case for it
@pytest.mark.parametrize(("name", "criterion"), [
    *((n, c) for n in ("portal", "stool_unit", "column", "clamped_bar")
      for c in ("combined", "axial")),
    ("bent_cantilever", "combined")])
def test_check_at_a_safety_factor_agrees_with_the_collapse_load(name, criterion):
    # frame.check's strength rules at safety factor γ pass exactly when the collapse factor of
    # the same criterion is at least γ: checked at 0.99 and 1.01 of a collapse factor of 2;
    # the cases govern by yield (portal, stool unit, bent cantilever), global buckling (the
    # column), member buckling (the clamped bar) and the axial criterion's two rules
    from fabflow.nodes.frame.fabrication import FabParams, check_report

    g = _scaled_to(_FRAMES[name](), 2.0, criterion)
    c = collapse_load(g, criterion=criterion)
    rules = ("yield", "buckling", "global_buckling")
    prm = FabParams(reach_box=None)
    below = check_report(g, prm, strength=criterion, safety_factor=0.99 * c.factor)
    above = check_report(g, prm, strength=criterion, safety_factor=1.01 * c.factor)
    assert all(below.checks[r]["passed"] for r in rules if r in below.checks), below.table
    failed = [r for r in rules if r in above.checks and not above.checks[r]["passed"]]
    expect = {"yield": "yield", "member_buckling": "buckling", "buckling": "buckling",
              "global_buckling": "global_buckling"}[c.mode]
    # past a bar's Euler load its amplified moment 1/(1 − N/N_cr) has no finite value, so the
    # combined yield rule fails with member buckling (worst: inf)
    also = {"yield"} if (c.mode, criterion) == ("member_buckling", "combined") else set()
    assert expect in failed and set(failed) <= {expect} | also, (c.mode, above.table)
    assert below.figures["safety_factor"] == pytest.approx(0.99 * c.factor)
    if criterion == "combined":  # λ on the design load whatever the factor checked
        assert below.figures["global_buckling_factor"] == pytest.approx(
            c.factor_global_buckling, rel=1e-9)


def test_check_refuses_a_safety_factor_below_one():
    from fabflow.nodes.frame.fabrication import check_report

    with pytest.raises(KernelError, match="safety_factor must be at least 1"):
        check_report(stool_unit(3, 4), safety_factor=0.8)
    rep = N.check(stool_unit(3, 4), safety_factor=1.5)
    assert rep.figures["safety_factor"] == 1.5
