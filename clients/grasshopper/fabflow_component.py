# ruff: noqa: UP004, UP031, B905  (runs in Rhino 8's CPython 3.9: keep it plain)
"""What the Grasshopper component decides, without Rhino (tested against the real server).

``fabflow_gh.py`` (the script inside Rhino) only turns Rhino geometry into flat arrays and back
and calls :meth:`Controller.solve` once per Grasshopper solution. Everything that decides lives
here, in plain Python 3.9 (standard library plus ``fabflow_bridge``):

- :class:`RisingEdge`: ``run`` (and ``cancel``) act on False -> True only, so a Toggle left on
  does not restart the run when the component re-solves after it finished;
- :func:`fingerprint`: what the inputs of a solution are (url, graph, mesh bytes, params, weld
  tolerance), so ``auto`` reruns exactly when one of them changed;
- :func:`weld_by_position`: merges vertices closer than a tolerance (meshes joined from
  separate parts arrive with duplicated seam vertices);
- :class:`Controller`: one worker thread per component, a newer request cancels and replaces
  the running one, the connection (and so the server session and its cache) is kept between
  runs and resumed after a drop (``fabflow_bridge.BridgeClient``), expiry requests to the UI
  are coalesced and rate-limited;
- :func:`grasshopper_outputs`: a run's outputs as flat byte arrays ready for Rhino's bulk
  constructors (``Point3d[]`` 24 bytes a vertex, ``MeshFace[]`` 16 bytes a face), numbers and
  a text summary.
"""

import array
import collections
import hashlib
import json
import math
import sys
import threading
import time

_LITTLE = sys.byteorder == "little"


def _bridge():
    mod = sys.modules.get("fabflow_bridge")
    if mod is None:
        import fabflow_bridge as mod  # next to this file (fabflow_gh.py loads it first)
    return mod


# ---------------------------------------------------------------------------------------------
# inputs
class RisingEdge(object):
    """True once when a boolean input goes from False to True (a Button press, a Toggle
    switched on); a Toggle held on gives True only on its first solution."""

    def __init__(self):
        self.previous = False

    def update(self, value):
        value = bool(value)
        rose = value and not self.previous
        self.previous = value
        return rose


def parse_params(items):
    """``{"node.param": value}`` from lines "node.param=value" (value JSON: 0.004, true,
    "text"; anything else is taken as a string). Empty lines and lines without "=" are
    skipped."""
    out = {}
    for it in items or []:
        if it is None:
            continue
        it = str(it).strip()
        if not it or "=" not in it:
            continue
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = json.loads(v)
        except ValueError:
            out[k.strip()] = v.strip()
    return out


class MeshData(object):
    """A mesh as two FLAT arrays: ``vertices`` (3n doubles, metres) and ``faces`` (3m vertex
    indices, triangles). Bytes in machine order are accepted as they are, so Rhino's
    ``Point3d[]`` / ``int[]`` copied in one block need no per-vertex Python loop."""

    def __init__(self, vertices, faces, name=""):
        self.vertices = self._arr(vertices, "d")
        if isinstance(faces, array.array):
            self.faces = faces
        elif isinstance(faces, (bytes, bytearray, memoryview)):
            self.faces = self._arr(faces, "i")  # Rhino's int[] (Mesh.Faces.ToIntArray)
        else:
            self.faces = array.array("q", faces)
        if len(self.vertices) % 3 or len(self.faces) % 3:
            raise ValueError("vertices must be 3n doubles and faces 3m indices")
        self.name = name
        self._digest = None

    @staticmethod
    def _arr(data, typecode):
        if isinstance(data, array.array) and data.typecode == typecode:
            return data
        a = array.array(typecode)
        if isinstance(data, (bytes, bytearray, memoryview)):
            a.frombytes(bytes(data))
        else:
            a.extend(data)
        return a

    @classmethod
    def from_lists(cls, vertices, faces, name=""):
        """From ``[(x, y, z)]`` and ``[(a, b, c)]`` (tests, small meshes)."""
        return cls(array.array("d", [float(c) for v in vertices for c in v]),
                   array.array("q", [int(i) for f in faces for i in f]), name)

    @property
    def n_vertices(self):
        return len(self.vertices) // 3

    @property
    def n_faces(self):
        return len(self.faces) // 3

    def digest(self):
        """SHA-1 of the coordinates and indices (what ``auto`` compares)."""
        if self._digest is None:
            h = hashlib.sha1()
            h.update(self.vertices.tobytes())
            h.update(self.faces.typecode.encode("ascii"))
            h.update(self.faces.tobytes())  # as they are (no int32 -> int64 widening here)
            self._digest = h.hexdigest()
        return self._digest


def fingerprint(url, token, graph, mesh_in, mesh, overrides, weld_tolerance=0.0):
    """A string that changes exactly when an input of the run changes (the mesh by its
    bytes, params by value, not by object identity)."""
    h = hashlib.sha1()
    h.update(json.dumps([url or "", token or "", graph or "", mesh_in or "",
                         mesh.digest() if mesh is not None else None,
                         sorted((overrides or {}).items()), float(weld_tolerance or 0.0)],
                        sort_keys=True, default=repr).encode("utf-8"))
    return h.hexdigest()


# ---------------------------------------------------------------------------------------------
# weld
def weld_by_position(vertices, faces, tolerance):
    """Merge vertices closer than ``tolerance`` (Euclidean, same units as the coordinates).

    ``vertices``: flat doubles (3n), ``faces``: flat indices (3m). Every vertex is mapped to
    the EARLIEST kept vertex within ``tolerance`` of it, or kept itself (so the result does not
    depend on the grid, and equals the brute-force rule); faces are renumbered and those whose
    corners merged into fewer than three vertices are dropped. Vertices with non-finite
    coordinates are never merged. Returns ``(vertices array('d'), faces array('q'), info)``
    with ``info`` = {vertices_before, vertices_after, merged, faces_dropped}.

    A uniform grid of cell 2 * tolerance: the vertices within ``tolerance`` of a point lie in
    the at most 2 x 2 x 2 cells its tolerance box touches; exact repeats of a position (most
    seam vertices) are answered from a dict first. O(n) expected.
    """
    v = vertices if isinstance(vertices, array.array) else array.array("d", vertices)
    f = faces
    n = len(v) // 3
    tol = float(tolerance)
    if not (tol > 0.0) or n == 0:
        return array.array("d", v), array.array("q", f), {
            "vertices_before": n, "vertices_after": n, "merged": 0, "faces_dropped": 0}
    cell = 2.0 * tol
    tol2 = tol * tol
    grid = {}
    exact = {}
    kept = array.array("d")
    remap = array.array("q", bytes(8 * n))
    floor = math.floor
    isfinite = math.isfinite
    xs, ys, zs = v[0::3], v[1::3], v[2::3]
    for i in range(n):
        x, y, z = xs[i], ys[i], zs[i]
        if not (isfinite(x) and isfinite(y) and isfinite(z)):
            remap[i] = len(kept) // 3
            kept.extend((x, y, z))
            continue
        p = (x, y, z)
        best = exact.get(p, -1)
        if best != -1:  # the same position as an earlier vertex: the same answer
            remap[i] = best
            continue
        x0, x1 = int(floor((x - tol) / cell)), int(floor((x + tol) / cell))
        y0, y1 = int(floor((y - tol) / cell)), int(floor((y + tol) / cell))
        z0, z1 = int(floor((z - tol) / cell)), int(floor((z + tol) / cell))
        for cx in range(x0, x1 + 1):
            for cy in range(y0, y1 + 1):
                for cz in range(z0, z1 + 1):
                    for k in grid.get((cx, cy, cz), ()):
                        if best != -1 and k > best:
                            continue
                        dx = kept[3 * k] - x
                        dy = kept[3 * k + 1] - y
                        dz = kept[3 * k + 2] - z
                        if dx * dx + dy * dy + dz * dz <= tol2:
                            best = k
        if best == -1:
            best = len(kept) // 3
            kept.extend((x, y, z))
            key = (int(floor(x / cell)), int(floor(y / cell)), int(floor(z / cell)))
            grid.setdefault(key, []).append(best)
        remap[i] = best
        exact[p] = best
    out = array.array("q")
    dropped = 0
    for j in range(0, len(f), 3):
        a, b, c = remap[f[j]], remap[f[j + 1]], remap[f[j + 2]]
        if a == b or b == c or a == c:
            dropped += 1
            continue
        out.extend((a, b, c))
    after = len(kept) // 3
    return kept, out, {"vertices_before": n, "vertices_after": after, "merged": n - after,
                       "faces_dropped": dropped}


# ---------------------------------------------------------------------------------------------
# outputs
def _le_bytes(a):
    if not _LITTLE:
        a = array.array(a.typecode, a)
        a.byteswap()
    return a.tobytes()


def mesh_face_bytes(faces):
    """Triangles (flat indices, any integer ``array``) as the bytes of a ``MeshFace[]``: four
    int32 per face, the last repeating the third (Rhino's triangle). C-level slices only."""
    if isinstance(faces, array.array) and faces.typecode == "q" and _LITTLE:
        # int64 -> int32 by taking every low word (indices are < 2**31): C-level copies only
        f = array.array("i")
        f.frombytes(memoryview(faces.tobytes()).cast("i")[0::2].tobytes())
    else:
        f = array.array("i", faces)
    m = len(f) // 3
    q = array.array("i", bytes(16 * m))
    q[0::4] = f[0::3]
    q[1::4] = f[1::3]
    q[2::4] = f[2::3]
    q[3::4] = f[2::3]
    return q.tobytes()


def _flat_doubles(a):
    """The flat float64 data of a received Array (any float dtype) as machine-order bytes."""
    d = a.data
    if isinstance(d, array.array) and d.typecode == "d":
        return d.tobytes()
    return array.array("d", [float(x) for x in d]).tobytes()


def _frame_lines(value):
    """A Frame's bars as polylines: each continuous bar (chain) one polyline, each straight
    bar a segment. Returns a list of flat-double byte strings."""
    nodes = value.get("nodes")
    if nodes is None:
        return []
    P = list(nodes.data)
    out = []
    kinds = value.get("bar_kind")
    bars = value.get("bars")
    for chain in value.get("chains") or []:
        idx = list(chain.data) if hasattr(chain, "data") else list(chain)
        pts = array.array("d")
        for k in idx:
            pts.extend(P[3 * int(k):3 * int(k) + 3])
        out.append(pts.tobytes())
    if bars is not None and kinds is not None:
        B = list(bars.data)
        for i, kind in enumerate(kinds.data):
            if int(kind) == 1:
                a, b = int(B[2 * i]), int(B[2 * i + 1])
                out.append(array.array("d", P[3 * a:3 * a + 3] + P[3 * b:3 * b + 3]).tobytes())
    return out


_PLURAL = {"mesh": "meshes", "polyline": "polylines", "bar line": "bar lines"}


def grasshopper_outputs(outputs):
    """A run's outputs (``BridgeClient.run``'s plain Python) as what the component shows.

    Returns {"names": the output names, sorted (``summary`` follows them),
    "meshes": [(name, vertex bytes (24 a vertex), MeshFace bytes (16 a face))],
    "curves": [(name, point bytes (24 a point), closed)], "numbers": [(name, [float])],
    "summary": ["name: what"]}, sorted by output name. Meshes come from Mesh and Patch
    outputs (and lists of them), curves from Polylines and Frame outputs, numbers from
    numbers, number lists, arrays and fields.
    """
    fb = _bridge()
    res = {"names": sorted(outputs), "meshes": [], "curves": [], "numbers": [],
           "summary": []}
    for name in res["names"]:
        value = outputs[name]
        items = value if isinstance(value, list) else [value]
        kinds = collections.Counter()
        for item in items:
            m = item.get("mesh") if isinstance(item, dict) and item.get("type") == "Patch" \
                else item
            if isinstance(m, dict) and isinstance(m.get("vertices"), fb.Array) and \
                    isinstance(m.get("faces"), fb.Array):
                res["meshes"].append((name, _flat_doubles(m["vertices"]),
                                      mesh_face_bytes(m["faces"].data)))
                kinds["mesh"] += 1
                continue
            if isinstance(item, dict) and item.get("type") == "Polylines":
                lines = item.get("lines") or []
                closed = item.get("closed") or [False] * len(lines)
                for ln, c in zip(lines, closed):
                    if isinstance(ln, fb.Array):
                        res["curves"].append((name, _flat_doubles(ln), bool(c)))
                kinds["polyline"] += len(lines)
                continue
            if isinstance(item, dict) and item.get("type") == "Frame":
                for pts in _frame_lines(item):
                    res["curves"].append((name, pts, False))
                    kinds["bar line"] += 1
                continue
        nums = fb.numbers(value)
        if nums is not None:
            res["numbers"].append((name, nums))
        if kinds:
            what = ", ".join("%d %s" % (k, w if k == 1 else _PLURAL[w])
                             for w, k in sorted(kinds.items()))
        elif nums is not None:
            what = " ".join("%.6g" % x for x in nums[:8]) + (" ..." if len(nums) > 8 else "")
        elif isinstance(value, dict):
            what = str(value.get("type"))
        else:
            what = repr(value)[:80]
        res["summary"].append("%s: %s" % (name, what))
    return res


# ---------------------------------------------------------------------------------------------
# the controller
class _Request(object):
    def __init__(self, fp, url, token, graph, mesh_in, mesh, overrides, weld_tolerance,
                 run_id):
        self.fp = fp
        self.url = url
        self.token = token
        self.graph = graph
        self.mesh_in = mesh_in
        self.mesh = mesh
        self.overrides = overrides
        self.weld_tolerance = weld_tolerance
        self.run_id = run_id
        self.cancel_requested = False
        self.accepted = False


class Controller(object):
    """The state of one component between Grasshopper solutions (keep it in
    ``scriptcontext.sticky``), driving one :class:`fabflow_bridge.BridgeClient`.

    ``notify()`` asks Grasshopper for a new solution; it is called from worker threads, so the
    script passes a function that hops to the UI thread (``RhinoApp.InvokeOnUiThread``). It is
    called at most every ``progress_gap`` seconds while events arrive (the latest state is
    always shown: a trailing call follows), never while a requested solution has not happened
    yet, and once when a run ends.
    """

    def __init__(self, notify=None, client_factory=None, progress_gap=0.25, log_lines=200):
        self.notify = notify
        self.client_factory = client_factory
        self.progress_gap = progress_gap
        self.run_edge = RisingEdge()
        self.cancel_edge = RisingEdge()
        self.runs_started = 0
        self.solutions = 0
        self.notifications = 0
        self._lock = threading.RLock()
        self._client = None
        self._client_key = None
        self._thread = None
        self._current = None
        self._next = None
        self._last_fp = None  # fingerprint of the latest requested run
        self._latest = None   # the latest finished run (status)
        self._shown = None    # the latest finished run that has outputs
        self._result_id = 0
        self._error = None
        self._progress = ""
        self._log = collections.deque(maxlen=log_lines)
        self._weld_cache = None  # (mesh digest, tolerance, packed value, info)
        self._weld_info = None
        self._expire_pending = False
        self._expire_asked = 0.0
        self._last_expire = 0.0
        self._timer = None

    # -- one Grasshopper solution -------------------------------------------------------------
    def solve(self, url=None, token=None, graph=None, mesh=None, mesh_in=None, params=None,
              run=False, auto=False, cancel=False, weld_tolerance=0.0):
        """Decide what this solution does and return what the component shows (a dict, see
        :meth:`view`). ``mesh``: None, a :class:`MeshData`, or a function returning one (read
        only when needed: on a rising ``run``, or every solution when ``auto`` is on).
        ``params``: lines "node.param=value". ``weld_tolerance``: metres, 0 for none."""
        with self._lock:
            self.solutions += 1
            self._expire_pending = False
        url = url or "ws://127.0.0.1:8765"
        run_rose = self.run_edge.update(run)
        if self.cancel_edge.update(cancel):
            self.cancel()
        if (run_rose or auto) and graph:
            try:
                m = mesh() if callable(mesh) else mesh
                overrides = parse_params(params)
                fp = fingerprint(url, token, graph, mesh_in or "mesh", m, overrides,
                                 weld_tolerance)
                with self._lock:
                    busy_fp = self._next.fp if self._next is not None else (
                        self._current.fp if self._current is not None else None)
                    if run_rose:
                        start = fp != busy_fp  # pressing again for what already runs: no-op
                    else:
                        start = fp != self._last_fp
                if start:
                    self.submit(_Request(fp, url, token, graph, mesh_in or "mesh", m,
                                         overrides, float(weld_tolerance or 0.0), None))
            except Exception as exc:  # noqa: BLE001 - shown on the component
                with self._lock:
                    self._error = "%s: %s" % (type(exc).__name__, exc)
        return self.view()

    def submit(self, req):
        """Run ``req`` now, or, if a run is going, cancel it and run ``req`` right after."""
        with self._lock:
            self.runs_started += 1
            req.run_id = "gh-%d-%d" % (int(time.time() * 1000), self.runs_started)
            self._last_fp = req.fp
            self._error = None
            if self._thread is not None:
                self._next = req  # replaces a waiting one
                if not self._current.cancel_requested:
                    self._log.append("superseded %s: inputs changed" % self._current.run_id)
                    self._cancel_locked(self._current)
                return
            self._current = req
            self._progress = "starting"
            th = threading.Thread(target=self._worker, name="fabflow-gh-run")
            th.daemon = True
            self._thread = th
        th.start()

    def cancel(self):
        """Cancel the running run and drop a waiting one."""
        with self._lock:
            self._next = None
            if self._current is not None:
                self._log.append("cancel %s" % self._current.run_id)
                self._cancel_locked(self._current)

    def _cancel_locked(self, req):
        req.cancel_requested = True
        client = self._client
        if client is not None and req.accepted:
            try:
                client.cancel(req.run_id)
            except Exception:  # noqa: BLE001 - the worker resends it after a reconnect
                pass

    # -- the worker thread --------------------------------------------------------------------
    def _client_for(self, req):
        fb = _bridge()
        key = (req.url, req.token or None)
        with self._lock:
            client = self._client if self._client_key == key else None
            old = self._client if client is None else None
        if old is not None:
            try:
                old.close()
            except Exception:  # noqa: BLE001
                pass
        if client is None:
            factory = self.client_factory or fb.BridgeClient
            client = factory(req.url, req.token or None)
            with self._lock:
                self._client, self._client_key = client, key
                self._log.append("connected to %s (session %s)" % (req.url, client.session))
        return client

    def _inputs_for(self, req):
        fb = _bridge()
        if req.mesh is None:
            return {}
        m = req.mesh
        key = (m.digest(), req.weld_tolerance)
        cache = self._weld_cache
        if cache is not None and cache[0] == key:
            packed, info = cache[1], cache[2]
        else:
            if req.weld_tolerance > 0:
                v, f, info = weld_by_position(m.vertices, m.faces, req.weld_tolerance)
            else:
                v, f, info = m.vertices, m.faces, None
            packed = fb.pack_mesh_arrays(v, f, name=m.name, face_typecode=f.typecode)
            self._weld_cache = (key, packed, info)
        with self._lock:
            self._weld_info = info
            if info is not None and info["merged"]:
                self._log.append("welded %d vertices (%d -> %d), %d faces dropped"
                                 % (info["merged"], info["vertices_before"],
                                    info["vertices_after"], info["faces_dropped"]))
        return {req.mesh_in: packed}

    def _worker(self):
        fb = _bridge()
        while True:
            with self._lock:
                req = self._current
            res, err = None, None
            try:
                if req.cancel_requested:
                    res = {"run_id": req.run_id, "ok": False, "cancelled": True, "outputs": {},
                           "missing": [], "counts": {}, "error": None}
                else:
                    client = self._client_for(req)
                    inputs = self._inputs_for(req)
                    res = client.run(req.graph, inputs=inputs, overrides=req.overrides,
                                     run_id=req.run_id,
                                     on_event=lambda m, req=req: self._on_event(req, m))
            except Exception as exc:  # noqa: BLE001 - shown on the component
                err = "%s: %s" % (type(exc).__name__, exc)
                if not isinstance(exc, fb.BridgeError) or exc.code == "closed":
                    self._drop_client()  # an answer of the server keeps the connection
            view = None
            if res is not None:
                try:
                    view = grasshopper_outputs(res.get("outputs") or {})
                except Exception as exc:  # noqa: BLE001
                    err = "outputs: %s: %s" % (type(exc).__name__, exc)
            with self._lock:
                self._finish(req, res, err, view)
                if self._next is not None:
                    self._current, self._next = self._next, None
                    self._progress = "starting"
                    continue
                self._current = None
                self._thread = None
            self._request_expire(force=True)
            return

    def _drop_client(self):
        with self._lock:
            client, self._client, self._client_key = self._client, None, None
        if client is not None:
            try:
                client.close()
            except Exception:  # noqa: BLE001
                pass

    def _finish(self, req, res, err, view):
        if err is not None and res is None:
            self._error = err
            self._latest = {"run_id": req.run_id, "ok": False, "cancelled": False,
                            "error": err, "counts": {}, "fingerprint": req.fp,
                            "not_run": True}
            self._log.append("error %s" % err)
            self._progress = "error"
            return
        if err is not None:
            res = dict(res)
            res["error"] = err
        entry = {"run_id": req.run_id, "ok": res.get("ok"), "cancelled": res.get("cancelled"),
                 "error": res.get("error"), "counts": res.get("counts", {}),
                 "missing": res.get("missing", []), "reconnects": res.get("reconnects", 0),
                 "fingerprint": req.fp, "outputs": view}
        self._latest = entry
        if view is not None and (view["meshes"] or view["curves"] or view["numbers"] or
                                 view["summary"]):
            self._shown = entry
            self._result_id += 1
        state = "cancelled" if entry["cancelled"] else ("ok" if entry["ok"] else "failed")
        self._progress = "%s %s" % (state, " ".join("%s %d" % kv for kv in
                                                    sorted(entry["counts"].items())))
        self._log.append("run_finished %s %s" % (req.run_id, self._progress))

    def _on_event(self, req, m):
        t = m.get("type")
        line = None
        with self._lock:
            if t == "accepted":
                req.accepted = True
                if req.cancel_requested:
                    self._cancel_locked(req)
            if t == "node_progress":
                self._progress = "%s %3.0f%% %s" % (m.get("node"), 100 * m.get("fraction", 0),
                                                    m.get("message") or "")
            elif t == "node_started":
                self._progress = "%s ..." % m.get("node")
            elif t == "node_finished":
                line = "node_finished %s%s %.2f s" % (m.get("node"),
                                                      " (cached)" if m.get("cached") else "",
                                                      m.get("seconds") or 0.0)
            elif t in ("node_failed", "node_skipped", "warning", "cancelled"):
                line = "%s %s %s" % (t, m.get("node") or "", m.get("error") or
                                     m.get("message") or m.get("reason") or "")
            elif t == "reconnected":
                line = "connection dropped: reconnected, %s (replayed %s, lost %s)" % (
                    "session resumed" if m.get("resumed") else "new session, run sent again",
                    m.get("replayed"), m.get("lost"))
            if line is not None:
                self._log.append(line.strip())
                self._progress = line.strip()
        self._request_expire()

    # -- asking Grasshopper for a solution ----------------------------------------------------
    def _request_expire(self, force=False):
        if self.notify is None:
            return
        with self._lock:
            now = time.time()
            if self._expire_pending and now - self._expire_asked < 2.0:
                return  # a solution is coming and will show the latest state
            wait = self.progress_gap - (now - self._last_expire)
            if not force and wait > 0:
                if self._timer is None:
                    self._timer = threading.Timer(wait, self._trailing)
                    self._timer.daemon = True
                    self._timer.start()
                return
            self._expire_pending = True
            self._expire_asked = self._last_expire = now
            self.notifications += 1
        self.notify()

    def _trailing(self):
        with self._lock:
            self._timer = None
        self._request_expire(force=True)

    # -- what the component shows -------------------------------------------------------------
    def busy(self):
        with self._lock:
            return self._thread is not None

    def view(self):
        """{status, running, progress, message, log, result (the latest finished run: run_id,
        ok, cancelled, error, counts, missing, reconnects), outputs (see
        :func:`grasshopper_outputs`, of the latest run that produced any; kept while a new
        run goes), result_id (changes when ``outputs`` does), stale (``outputs`` are of other
        inputs than the latest request), weld, runs_started, session}."""
        with self._lock:
            running = self._thread is not None
            latest = self._latest
            if running:
                status = "running"
            elif self._error and (latest is None or latest.get("error") != self._error):
                status = "error: " + self._error  # the inputs could not be read
            elif latest is not None and latest.get("not_run"):
                status = "error: " + latest["error"]  # no connection, refused by the server
            elif latest is None:
                status = "idle"
            else:
                status = "cancelled" if latest["cancelled"] else (
                    "ok" if latest["ok"] else "failed")
                if latest.get("error"):
                    status += ": " + latest["error"]
            shown = self._shown
            progress = self._progress
            return {
                "status": status, "running": running, "progress": progress,
                "message": (progress if running else status)[:40],
                "log": list(self._log),
                "result": None if latest is None else dict(
                    (k, v) for k, v in latest.items() if k != "outputs"),
                "outputs": None if shown is None else shown["outputs"],
                "result_id": self._result_id,
                "stale": shown is not None and shown["fingerprint"] != self._last_fp,
                "weld": self._weld_info, "runs_started": self.runs_started,
                "session": None if self._client is None else self._client.session,
            }

    def close(self):
        """Cancel what runs and close the connection (the component was removed)."""
        self.cancel()
        self._drop_client()
