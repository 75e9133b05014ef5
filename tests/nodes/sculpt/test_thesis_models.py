"""The thesis's four RobotSculptor models (Table 5.1) as example graphs: a torso (5 patches), a
face in three styles of strokes (6, 7 and 9 patches), an eye (3) and a Moebius ring (8: the
outer patches with the loop's bottom blade, the inner ones with its side blade).

Each graph's decomposition gives the stated patch count (one patch per stroke, every patch
planned by default), the ring's blades per patch on the right side of the ring, and one coarse
patch planned and verified safe at export (every patch planned or refused with a reason, no
unsafe sample in the program)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from fabflow.engine.graph import load_graph
from fabflow.engine.registry import Registry
from fabflow.engine.run import Engine
from fabflow.nodes.mesh.primitives import make_primitive

GRAPHS = Path(__file__).resolve().parents[3] / "graphs"
MODULES = ("fabflow.nodes.mesh.nodes", "fabflow.nodes.field.nodes", "fabflow.nodes.sculpt.nodes")
#: graph -> the thesis's patch count (Table 5.1)
MODELS = {"sculpt_torso.yaml": 5, "sculpt_face.yaml": 6, "sculpt_face_7.yaml": 7,
          "sculpt_face_9.yaml": 9, "sculpt_eye.yaml": 3, "sculpt_mobius.yaml": 8}


def _registry() -> Registry:
    reg = Registry()
    for m in MODULES:
        reg.add_module(m)
    return reg


def run(graph: str, outputs: list[str], **inputs):
    reg = _registry()
    res = Engine(reg).run(load_graph(str(GRAPHS / graph), reg), inputs=inputs,
                          executor="serial", outputs=outputs)
    return res


def _ok(res):
    bad = {k: s.error for k, s in res.status.items() if s.state == "failed"}
    assert res.ok, bad
    return res.outputs


@pytest.mark.parametrize("graph", list(MODELS))
def test_decomposition_gives_the_thesis_patch_count(graph):
    n = MODELS[graph]
    lay = _ok(run(graph, ["layout"]))["layout"]
    # one patch per stroke (no two strokes merged), each a real region of the surface
    assert [list(g) for g in lay.groups] == [[k] for k in range(n)]
    counts = np.bincount(lay.labels[lay.labels >= 0], minlength=n)
    assert len(counts) == n and counts.min() > 150, counts
    # every stroke lies in its own patch: the faces nearest its snapped points carry its label
    c = lay.mesh.vertices[lay.mesh.faces].mean(axis=1)
    for k, s in enumerate(lay.strokes):
        near = np.argmin(np.linalg.norm(c[None] - np.asarray(s)[:, None], axis=2), axis=1)
        assert np.mean(lay.labels[near] == k) >= 0.6, (k, lay.labels[near])
    # the graph plans every patch by default, each once
    doc = yaml.safe_load((GRAPHS / graph).read_text())
    assert sorted(doc["inputs"]["plan_patches"]["default"]["value"]) == list(range(n))


def test_mobius_blades_per_patch_outer_bottom_inner_side():
    """The ring's outer patches are cut with the bottom blade and its inner ones with the side
    blade (sculpt.tool_frames blades), carried in the ToolPoses the planner reads; the strokes
    put patches 0-3 on the outside of the ring (beyond its centre circle) and 4-7 on the
    inside. Coarse ring (resolution 80) to keep it small."""
    coarse = make_primitive("mobius", resolution=80)
    poses = _ok(run("sculpt_mobius.yaml", ["poses"], surface=coarse))["poses"]
    assert len(poses) == 8
    r = []
    for k, tp in enumerate(poses):
        side = k >= 4
        assert tp.attrs["blade"] == ("side" if side else "bottom"), k
        assert tp.attrs["blade_angle"] == (60.0 if side else 0.0), k
        # distance of the samples from the ring's axis against its centre circle (0.12 m)
        r.append(np.median(np.linalg.norm(tp.positions[:, :2], axis=1)))
        assert (r[k] < 0.12) if side else (r[k] > 0.12), (k, r[k])
    # at each of the four angles the outer patch lies farther out than the inner one
    assert all(r[k] > r[k + 4] + 0.004 for k in range(4)), r


def test_blades_must_name_a_blade():
    """A wrong blade name is refused with what to give, before any frame is computed."""
    from types import SimpleNamespace

    from fabflow.engine import NodeError
    from fabflow.nodes.sculpt.nodes import tool_frames

    with pytest.raises(NodeError, match=r"blades=\['bottom', 'knife'\].*bottom \| side \| auto"):
        tool_frames(SimpleNamespace(index=0), SimpleNamespace(), blades=["bottom", "knife"])


def test_eye_patch_planned_coarse_and_exported_safe():
    """The eyeball patch of the eye, thinned to about 30 samples and few iterations: planned,
    every sample safe, and the export's own re-verification accepts it into the program."""
    out = _ok(run("sculpt_eye.yaml", ["plan_reports", "trajectory", "program"],
                  plan_patches=[1], plan_max_samples=30, plan_iters=6))
    (rep,) = out["plan_reports"]
    assert rep.checks["all_samples_safe"]["passed"]
    assert rep.figures["cut_samples"] >= 20
    tr = out["trajectory"]
    ins = np.asarray(tr.attrs.get("densified", np.zeros(len(tr), bool)), bool)
    assert len(tr) and tr.safe[~ins].all()  # sculpt.densify's samples: verified at export
    ver = out["program"].verification
    assert [(p["patch"], p["passed"]) for p in ver["patches"]] == [(1, True)], ver["patches"]
    assert out["program"].programs and ver["duration_s"] > 0
    idx = np.asarray(ver["exported_samples"])
    assert (tr.safe | ins)[idx[idx >= 0]].all()
    _assert_whole_model(out, 1)


# ---------------------------------------------------------------------------------------------
# the whole-model checks (used above on one patch; a slow default run of every graph belongs
# here once one has been run to its end on this machine: none finished in the session that
# wrote these graphs, see README "the thesis's four models")
def _assert_whole_model(out, n: int) -> None:
    """Every one of the n patches planned (or its paths refused with a reason), every patch
    exported or refused by the export with its reason, no unsafe sample in the program."""
    reps, tr, prog = out["plan_reports"], out["trajectory"], out["program"]
    assert len(reps) == n  # every patch planned (or its paths refused with a reason)
    for rep in reps:
        refused = rep.checks.get("no_refused_paths", {"passed": True, "paths": {}})
        for path, why in refused.get("paths", {}).items():
            assert isinstance(why, str) and why.strip(), (rep.title, path, why)
    ver = prog.verification
    for p in ver["patches"]:
        assert p["passed"] or p["reasons"], p  # exported, or refused with its reason
    idx = np.asarray(ver["exported_samples"])
    # nothing unsafe reaches the program: the planner's samples are safe, the ones
    # sculpt.densify inserted (safe False) passed the export's own verification of their patch
    ins = np.asarray(tr.attrs.get("densified", np.zeros(len(tr), bool)), bool)
    assert (tr.safe | ins)[idx[idx >= 0]].all()
    assert ver["samples_in"] == len(tr)
    assert ver["refused"] == [p["patch"] for p in ver["patches"] if not p["passed"]]
