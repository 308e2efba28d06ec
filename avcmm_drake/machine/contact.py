"""Geometric queries of the probing engine on the station's scene graph.

Two kinds of query, both through Drake's ``QueryObject``:

* ``material_distance``: signed distance from a point (the tip centre) to the
  workpieces' exact contact surfaces.  A workpiece's material is the union of its
  ``contact_solid_*`` primitives minus the union of its ``contact_void_*``
  primitives (holes); its distance is ``max(min_solid d, -min_void d)``, which is
  exact wherever one face is nearest (every probed face, bore and boss) and a
  lower bound near edges.  Above a hole's rim (outside the solid and inside the
  void, with the nearest point on the rim's edge) ``max`` would be up to 29 % of
  the distance short, so a ball overhanging a rim touched it early with a surface
  point in the air; there the distance to the edge is taken instead, exact where
  the two surfaces meet at right angles (every void of the library: bores through
  planar faces; see ``_edge``).  Voids of through holes reach 0.3 m beyond the
  part so their end caps never take part.  The function is 1-Lipschitz, so
  stepping along a line by ``d - r_tip`` never passes through a surface.
* ``clearance``: the smallest signed distance between the moving (tool-side)
  and stationary (part-side) crash geometries that the collision filters leave,
  with the names of the closest pair.

Points are given in machine coordinates M; the station's part side is fixed in M,
so the distance query can use any context (its M pose maps points to world).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

__all__ = ["SurfaceHit", "Clearance", "TipQuery", "material_distance", "tip_free_travel", "clearance",
           "geometry_label"]


@dataclass(frozen=True)
class SurfaceHit:
    """Nearest workpiece surface to a point.

    distance : signed distance of the point to the material [m] (inf when nothing is near).
    point_M : nearest surface point in M.
    normal_M : outward unit surface normal in M (out of the material).
    workpiece : name of the workpiece, geometry : name of the active primitive.
    """

    distance: float
    point_M: np.ndarray
    normal_M: np.ndarray
    workpiece: str
    geometry: str


@dataclass(frozen=True)
class Clearance:
    """Smallest tool-to-part distance [m] and the pair, or distance = inf if none within range.

    The pair's names (``tool_geometry``, ``part_geometry``, ``tool_body``, ``part_body``;
    "" when none is within range) are looked up from the scene graph's inspector when first
    read: the engine reads them only to name a crash, and the look-up costs more than many
    of its queries.
    """

    distance: float
    tool_id: object = None  # GeometryId of the tool-side geometry of the closest pair
    part_id: object = None  # GeometryId of the part-side one
    station: object = field(default=None, repr=False, compare=False)
    # clearance(tip_planes=True): the tip's exact pairs as (unit normal in M from the shape to
    # the tip, distance [m]), and the smallest distance of the other pairs [m] (inf: none)
    planes: tuple = ()
    others: float = math.inf

    @cached_property
    def _labels(self) -> tuple[str, str, str, str]:
        if self.tool_id is None:
            return "", "", "", ""
        tool_body, tool_geom = geometry_label(self.station, self.tool_id)
        part_body, part_geom = geometry_label(self.station, self.part_id)
        return tool_geom, part_geom, tool_body, part_body

    @property
    def tool_geometry(self) -> str:
        return self._labels[0]

    @property
    def part_geometry(self) -> str:
        return self._labels[1]

    @property
    def tool_body(self) -> str:
        return self._labels[2]

    @property
    def part_body(self) -> str:
        return self._labels[3]


FAR = SurfaceHit(math.inf, np.full(3, np.nan), np.full(3, np.nan), "", "")


def geometry_label(station, gid) -> tuple[str, str]:
    """(body name, geometry name) of a geometry id; a workpiece or fixture is named by its instance."""
    h = station.handles()
    plant = station.plant
    body = plant.GetBodyFromFrameId(h["inspector"].GetFrameId(gid))
    instance = body.model_instance()
    name = plant.GetModelInstanceName(instance) if instance in h["part_instances"] else body.name()
    return name, h["inspector"].GetName(gid).split("::")[-1]


def _pose_arrays(h, X_WM):
    """(R_WM, p_WM) of ``X_WM`` as numpy arrays, kept for the last pose asked for.

    A RigidTransform applied to a point from Python costs several microseconds through
    pydrake's shape-matching wrapper; the engine asks with the same pose every time.
    """
    cached = h.get("_X_WM_arrays")
    if cached is not None and cached[0] is X_WM:
        return cached[1], cached[2]
    R, p = X_WM.rotation().matrix(), X_WM.translation()
    h["_X_WM_arrays"] = (X_WM, R, p)
    return R, p


def _is_convex(shape) -> bool:
    from pydrake.geometry import Box, Capsule, Cylinder, Ellipsoid, Sphere

    return isinstance(shape, (Box, Capsule, Cylinder, Ellipsoid, Sphere))


def _primitive(h, gid):
    """One contact primitive's entry: (part index, is void, part name, name, R_MG, p_MG, convex)."""
    part, is_void = h["contact_kind"][gid]
    X = h["X_MG"][gid]
    return (part, is_void, h["part_names"][part], h["contact_names"][gid], X.rotation().matrix(),
            X.translation(), _is_convex(h["inspector"].GetShape(gid)))


def _primitives(h) -> dict:
    """Entries of the station's contact primitives by their GeometryId (built once, cached in ``h``)."""
    table = h.get("_contact_primitives")
    if table is None:
        table = h["_contact_primitives"] = {gid: _primitive(h, gid) for gid in h["contact_kind"]}
    return table


def _nearest_material(results, table, p_M, R_MQ) -> SurfaceHit:
    """The SurfaceHit of a point from its ``ComputeSignedDistanceToPoint`` results.

    ``table`` maps a result's geometry id to its primitive entry (:func:`_primitive`); other
    geometries are skipped.  ``R_MQ`` rotates the query's frame into M (None: it is M).
    """
    solids: dict = {}
    voids: dict = {}
    for r in results:
        e = table.get(r.id_G)
        if e is None:
            continue
        part = e[0]
        side = voids if e[1] else solids
        d = r.distance
        known = side.get(part)
        if known is None or d < known[0]:
            side[part] = (d, r, e)
    best = None
    for part, (d_solid, r_solid, e_solid) in solids.items():
        void = voids.get(part)
        edge = _edge(d_solid, r_solid, void) if void is not None else None
        if edge is not None:
            cand = (edge[0], edge, (e_solid, void[2]), 0.0)
        elif void is not None and -void[0] > d_solid:
            cand = (-void[0], void[1], void[2], -1.0)
        else:
            cand = (d_solid, r_solid, e_solid, 1.0)
        if best is None or cand[0] < best[0]:
            best = cand
    if best is None:
        return FAR
    d, r, e, sign = best
    if sign == 0.0:  # on the rim's edge: point and normal from the edge distance
        e_solid, e_void = e
        normal_M = r[1] if R_MQ is None else R_MQ @ r[1]
        return SurfaceHit(float(d), p_M - d * normal_M, normal_M, e_solid[2], f"{e_solid[3]}/{e_void[3]}")
    normal_M = np.asarray(r.grad_W) if R_MQ is None else R_MQ @ r.grad_W
    if sign < 0.0:
        normal_M = -normal_M
    return SurfaceHit(float(d), e[4] @ r.p_GN + e[5], normal_M, e[2], e[3])


def _free_travel(results, table, u_Q, radius: float, threshold: float) -> float:
    """tip_free_travel from a point's ``ComputeSignedDistanceToPoint`` results (``u_Q``: in their frame)."""
    free = threshold - radius
    for r in results:
        e = table.get(r.id_G)
        if e is None or e[1]:  # not a contact primitive, or a void
            continue
        d = r.distance
        if d <= radius:
            return 0.0
        if e[6]:
            closing = -float(np.asarray(r.grad_W) @ u_Q)  # rate at which the ball nears the plane
            if closing > 0.0:
                free = min(free, (d - radius) / closing)
        else:
            free = min(free, d - radius)
    return max(free, 0.0)


def material_distance(station, query_object, X_WM, p_M, threshold: float) -> SurfaceHit:
    """Signed distance from ``p_M`` to the nearest workpiece material (see module docstring).

    ``X_WM`` is the pose of M in the world of ``query_object``'s context.
    """
    h = station.handles()
    p_M = np.asarray(p_M, dtype=float)
    R_WM, p_WM = _pose_arrays(h, X_WM)
    results = query_object.ComputeSignedDistanceToPoint(R_WM @ p_M + p_WM, threshold)
    return _nearest_material(results, _primitives(h), p_M, h["R_MW"])


def tip_free_travel(station, query_object, X_WM, p_M, u_M, radius: float, threshold: float) -> float:
    """How far a ball of ``radius`` at ``p_M`` can translate along the unit ``u_M`` touching no material.

    A certificate for grazing motion, exact and conservative: for each contact solid
    within ``threshold`` of the centre that is convex (box, sphere, cylinder, capsule,
    ellipsoid), the plane through its nearest point with the outward normal n supports
    it, so the ball stays clear of that solid while ``d + t (n . u) > radius`` (d: the
    centre's distance); other solids (meshes) free only the ball ``d - radius``; solids
    farther than ``threshold`` free ``threshold - radius``.  Voids only remove material,
    so ignoring them is conservative.  Moving parallel to a face (n . u = 0) the face
    never limits the step, however small the clearance.  Returns 0 when the ball already
    touches a solid (then only the caller's distance certificate applies).
    """
    h = station.handles()
    R_WM, p_WM = _pose_arrays(h, X_WM)
    p_W = R_WM @ np.asarray(p_M, dtype=float) + p_WM
    u_W = R_WM @ np.asarray(u_M, dtype=float)
    return _free_travel(query_object.ComputeSignedDistanceToPoint(p_W, threshold), _primitives(h), u_W,
                        radius, threshold)


class TipQuery:
    """The tip's point queries (:func:`material_distance`, :func:`tip_free_travel`) on the contact primitives alone.

    The station's scene graph answers a point query with every geometry within reach, the
    crash pieces too, which the engine then skips one by one; here the workpieces' contact
    primitives are registered again, anchored at their poses in M, in a scene graph of their
    own (the same shapes), so a query sees only them and needs no change of frame.  The
    results are the station's queries' to rounding (~1e-17 m).  The scene graph is built
    once per station; each TipQuery has its own context of it.

    Parameters
    ----------
    station : the CmmStation whose workpieces' contact primitives are queried.

    Examples
    --------
    >>> from avcmm_drake import build_station, load_scenario
    >>> st = build_station(load_scenario("examples/scenarios/fn503_ring_gauge.yaml"))
    >>> hit = TipQuery(st).distance([0.25, 0.15, 0.0145], 0.05)  # the ring's axis, 19.07 mm from the bore
    >>> round(hit.distance * 1e3, 6), hit.geometry
    (19.068675, 'contact_void_bore')
    """

    def __init__(self, station):
        h = station.handles()
        scene = h.get("_tip_scene")
        if scene is None:
            scene = h["_tip_scene"] = _tip_scene(h)
        self._scene_graph, self._table = scene
        self._context = self._scene_graph.CreateDefaultContext()
        self._query = self._scene_graph.get_query_output_port().Eval(self._context)

    def distance(self, p_M, threshold: float) -> SurfaceHit:
        """:func:`material_distance` of ``p_M`` (M, m) within ``threshold`` [m]."""
        p_M = np.asarray(p_M, dtype=float)
        return _nearest_material(self._query.ComputeSignedDistanceToPoint(p_M, threshold), self._table, p_M, None)

    def free_travel(self, p_M, u_M, radius: float, threshold: float) -> float:
        """:func:`tip_free_travel` of a ball of ``radius`` at ``p_M`` along the unit ``u_M`` [m]."""
        results = self._query.ComputeSignedDistanceToPoint(np.asarray(p_M, dtype=float), threshold)
        return _free_travel(results, self._table, np.asarray(u_M, dtype=float), radius, threshold)


def _tip_scene(h):
    """(SceneGraph of the contact primitives anchored in M, their entries by its geometry ids)."""
    from pydrake.geometry import GeometryInstance, ProximityProperties, SceneGraph

    scene_graph = SceneGraph()
    source = scene_graph.RegisterSource("contact_primitives")
    table = {}
    for k, gid in enumerate(h["contact_kind"]):
        instance = GeometryInstance(h["X_MG"][gid], h["inspector"].GetShape(gid), f"contact_{k}")
        instance.set_proximity_properties(ProximityProperties())
        table[scene_graph.RegisterAnchoredGeometry(source, instance)] = _primitive(h, gid)
    return scene_graph, table


def _edge(a, r_solid, void):
    """(distance, unit gradient in W) to the edge where a void leaves a solid's face, or None.

    For a point outside the solid (``a = d_solid > 0``) and inside the void (``b = -d_void
    > 0``) whose nearest point on each surface alone is not material, the nearest material
    point is on the edge.  With the surfaces' outward normals n_S, n_V at the point and
    c = n_S . n_V, the distance to the edge of the two tangent half-spaces is
    sqrt((a^2 + b^2 + 2abc) / (1 - c^2)) along alpha n_S + beta n_V, alpha = (a + bc)/(1 - c^2),
    beta = -(b + ac)/(1 - c^2); it applies when alpha > 0 and beta < 0.  For a cylinder
    void through a planar face at right angles (c = 0) this is the exact distance
    sqrt(a^2 + b^2) to the rim circle; it is never below ``max(a, b)``.
    """
    b = -void[0]
    if not (a > 0.0 and b > 0.0):
        return None
    n_s, n_v = np.asarray(r_solid.grad_W), np.asarray(void[1].grad_W)
    c = float(n_s @ n_v)
    s2 = 1.0 - c * c
    alpha, beta = (a + b * c), -(b + a * c)
    if s2 < 1e-12 or alpha <= 0.0 or beta >= 0.0:
        return None
    v = (alpha * n_s + beta * n_v) / s2
    d = math.sqrt((a * a + b * b + 2.0 * a * b * c) / s2)
    return d, v / d


def clearance(station, query_object, max_distance: float, *, tip_planes: bool = False) -> Clearance:
    """Smallest distance between unfiltered tool and part crash geometries within ``max_distance``.

    With ``tip_planes``, the pairs of the stylus tip ball with a box, sphere, cylinder, capsule or
    half space are also returned as planes (:attr:`Clearance.planes`) and left out of
    :attr:`Clearance.others`: Drake computes those pairs exactly (the ball centre's distance to
    the shape, less the radius), and a convex shape's distance function lies above its tangent
    plane, so the tip stays clear of such a shape while ``d + n . delta > 0`` (``delta``: the
    tip's displacement, n: the unit normal from the shape to the tip).  Moving along a face (the
    table below a horizontal move) such a pair then never limits the step, as a ball of radius
    ``d`` would.
    """
    pairs = query_object.ComputeSignedDistancePairwiseClosestPoints(max_distance)
    if not pairs:
        return Clearance(math.inf)
    if len(pairs) == 1:
        closest = pairs[0]
        d = closest.distance
        distances = [d]
    else:
        distances = [p.distance for p in pairs]
        d = min(distances)
        closest = pairs[distances.index(d)]  # the first of equals, as min(pairs, key=...) picks
    a = closest.id_A
    b = closest.id_B
    h = station.handles()
    if a not in h["tool_id_set"]:
        a, b = b, a
    if not tip_planes:
        return Clearance(float(d), a, b, station)
    tip, exact = _tip_plane_shapes(station)
    planes, others = [], math.inf
    for pair, dist in zip(pairs, distances, strict=True):
        id_a, id_b = pair.id_A, pair.id_B
        if id_a == tip and id_b in exact:
            sign = 1.0  # nhat_BA points from the shape to the tip
        elif id_b == tip and id_a in exact:
            sign = -1.0
        else:
            others = min(others, dist)
            continue
        n_M = h["R_MW"] @ (sign * np.asarray(pair.nhat_BA_W))
        if math.isfinite(float(n_M @ n_M)):
            planes.append((n_M, float(dist)))
        else:  # no normal (touching): only the distance counts
            others = min(others, dist)
    return Clearance(float(d), a, b, station, planes=tuple(planes), others=float(others))


def _tip_plane_shapes(station):
    """(the tip's geometry id, the part geometries Drake measures exactly against it) of a station."""
    h = station.handles()
    known = h.get("_tip_plane_shapes")
    if known is None:
        from pydrake.geometry import Box, Capsule, Cylinder, HalfSpace, Sphere

        inspector = h["inspector"]
        tip = h["tip_id"]
        exact = set()
        if isinstance(inspector.GetShape(tip), Sphere):
            exact = {g for g in h["part_ids"]
                     if isinstance(inspector.GetShape(g), (Box, Capsule, Cylinder, HalfSpace, Sphere))}
        known = h["_tip_plane_shapes"] = (tip, exact)
    return known
