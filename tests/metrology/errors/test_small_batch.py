"""The contributors' evaluate on small and mid-size batches against independent references.

The evaluate internals were made cheap for one contact and one trial (the session machine measures
every hit that way): cached per-contributor constants, explicit component arithmetic instead of
``np.cross``, one interpolation per axis, the random deviates of a realization of a few trials
kept between calls.  These tests recompute each touched contributor's
displacements by a separate route, written out here (``np.interp`` and scipy's
``RegularGridInterpolator`` for the tables and maps, ``np.cross`` for the lever arms, a per-node
scalar loop for the probe rings, the random streams rebuilt from their documented keys), on
batches of m trials x n contacts including 1 x 1.

Tolerance: the references regroup the same sums (interpolate node values rather than weights,
products of lever arms and components in another order), so they agree to a few ulps of values of
about 1e-5 m: 1e-15 m is the brief's bound and is ~1e5 times the expected rounding.
"""

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator
from scipy.spatial.transform import Rotation

from avcmm_drake.metrology.errors import parametric as P
from avcmm_drake.metrology.errors._gp import SeededRealization, blocks, interp_weights, point_normals
from avcmm_drake.metrology.errors.base import ContactBatch
from avcmm_drake.metrology.errors.model import ERRORMAPS_DIR
from avcmm_drake.metrology.errors.probe import ProbeErrors, load_probe_map_set
from avcmm_drake.metrology.errors.volumetric_map import VolumetricMap, VolumetricMapErrors

ATOL = 1e-15  # m (see the module docstring)
SIZES = [(1, 1), (3, 1), (1, 5), (4, 7)]  # (trials, contacts)
# stylus setups (L, A) that the TP2 map set holds exactly
SETUPS = [(0.03, 0.0), (0.06, 0.0), (0.03, 45.0), (0.08, 90.0)]


@pytest.fixture(scope="module")
def tables():
    return P.ParametricTables.load(ERRORMAPS_DIR / "fn503" / "parametric.json")


@pytest.fixture(scope="module")
def gravity_map():
    return VolumetricMap.load(ERRORMAPS_DIR / "fn503" / "gravity_map_full.csv")


@pytest.fixture(scope="module")
def tp2_maps():
    return load_probe_map_set(ERRORMAPS_DIR / "tp2" / "maps.json")


def contacts(n: int, seed: int) -> ContactBatch:
    """n contacts inside the FN503 travel, mixed directions (a pole one), setups and head roll."""
    rng = np.random.default_rng(seed)
    axes = rng.uniform([0.05, 0.05, 0.12], [0.45, 0.25, 0.36], (n, 3))
    d = rng.normal(size=(n, 3))
    d[0] = [0.0, 0.0, -1.0] if n > 1 else d[0]
    d /= np.linalg.norm(d, axis=1)[:, None]
    setup = np.array([SETUPS[k % len(SETUPS)] for k in range(n)])
    b_deg = rng.choice([0.0, 90.0, -37.5], n)
    L = setup[:, 0]
    tip = axes + L[:, None] * rng.normal(size=(n, 3)) / np.sqrt(3.0)
    return ContactBatch(tip_center=tip, axes=axes, direction=d, a_deg=setup[:, 1], b_deg=b_deg,
                        stylus_length=L, tip_diameter=0.002)  # fmt: skip


def _contact_by_contact(pe, real, batch, got):
    """Each contact of ``batch`` evaluated on its own gives its column of the batch's values ``got``."""
    for k in range(batch.n):
        one = ContactBatch(tip_center=batch.tip_center[k:k + 1], axes=batch.axes[k:k + 1],
                           direction=batch.direction[k:k + 1], a_deg=batch.a_deg[k],
                           b_deg=batch.b_deg[k], stylus_length=batch.stylus_length[k],
                           tip_diameter=0.002)  # fmt: skip
        np.testing.assert_allclose(pe.evaluate(real, one)[:, 0], got[:, k], rtol=0, atol=ATOL)


# ----------------------------------------------------------------------------- parametric

def sensitivity_with_cross(kinematic_type, q, p):
    """The first-order chain written with np.cross (the form evaluate used before)."""
    tool, work = P._CHAINS[kinematic_type]
    S = np.zeros(q.shape[:-1] + (3, 21))
    eye = np.eye(3)
    ax = {"x": 0, "y": 1, "z": 2}

    def add(axis, sign, r, factor):
        for i in "xyz":
            S[..., :, P.COMPONENTS.index(f"d{i}_{axis}")] += factor * eye[ax[i]] * (sign if i == axis else 1.0)
            S[..., :, P.COMPONENTS.index(f"e{i}_{axis}")] += factor * np.cross(eye[ax[i]], r)
        for carriage, name, direction in (("x", "sxy", 1), ("z", "sxz", 0), ("z", "syz", 1)):
            if carriage == axis:
                S[..., direction, P.COMPONENTS.index(name)] -= factor * q[..., ax[axis]]

    r = np.array(p, dtype=float)
    for axis in reversed(tool):
        add(axis, 1.0, r, 1.0)
        r[..., ax[axis]] += q[..., ax[axis]]
    for axis in work:
        r[..., ax[axis]] += q[..., ax[axis]]
        add(axis, -1.0, r, -1.0)
    return S


@pytest.mark.parametrize("kinematic_type", P.KINEMATIC_TYPES)
def test_sensitivity_and_its_basis_match_the_cross_product_chain(kinematic_type):
    rng = np.random.default_rng(5)
    q = rng.uniform(-1.0, 1.0, (9, 3))
    p = rng.uniform(-0.3, 0.3, (9, 3))
    ref = sensitivity_with_cross(kinematic_type, q, p)
    np.testing.assert_allclose(P.sensitivity(kinematic_type, q, p), ref, rtol=0, atol=1e-15)
    u = np.hstack([np.ones((9, 1)), p, q])
    basis = (u @ P._sensitivity_basis(kinematic_type)).reshape(9, 3, 21)
    np.testing.assert_allclose(basis, ref, rtol=0, atol=1e-15)


def component_reference(pe, real: SeededRealization, q):
    """(trials, n, 21) components rebuilt with np.interp from the documented random streams."""
    t = pe.tables
    trials, n = real.trials, q.shape[0]
    mean = np.empty((n, 21))
    std = np.empty((n, 21))
    for a, k in zip("xyz", range(3), strict=True):
        for j, name in enumerate(P.AXIS_COMPONENTS[a]):
            mean[:, P.COMPONENTS.index(name)] = np.interp(q[:, k], t.grid[a], t.mean[a][:, j])
            std[:, P.COMPONENTS.index(name)] = np.interp(q[:, k], t.grid[a], t.std[a][:, j])
    sq = [P.COMPONENTS.index(s) for s in P.SQUARENESS]
    mean[:, sq], std[:, sq] = t.squareness_mean, t.squareness_std
    if pe.correlation == "independent":
        (_, _, z), = point_normals(real, P.CHUNK_TRIALS, q, 21)
        return mean + std * z
    # one block: the first child of the realization's seed sequence
    rng = np.random.default_rng(np.random.SeedSequence(list(real.seed)).spawn(1)[0])
    c = np.broadcast_to(mean, (trials, n, 21)).copy()
    for a, k in zip("xyz", range(3), strict=True):
        z = rng.standard_normal((6, trials, pe._sqrt[a].shape[1]))
        for j, name in enumerate(P.AXIS_COMPONENTS[a]):
            nodes = t.std[a][:, j] * (pe._sqrt[a] @ z[j].T).T  # (trials, grid nodes)
            for s in range(trials):
                c[s, :, P.COMPONENTS.index(name)] += np.interp(q[:, k], t.grid[a], nodes[s])
    c[..., sq] += (t.squareness_std * rng.standard_normal((trials, 3)))[:, None, :]
    return c


@pytest.mark.parametrize("correlation", ["per_machine", "independent"])
@pytest.mark.parametrize("trials,n", SIZES)
def test_parametric_evaluate_matches_reference(tables, correlation, trials, n):
    pe = P.ParametricErrors("moving_bridge", tables, correlation=correlation)
    batch = contacts(n, seed=10 * trials + n)
    real = pe.sample(np.random.default_rng(trials + 100 * n), trials)
    c = component_reference(pe, real, batch.axes)
    np.testing.assert_allclose(pe.components(real, batch.axes), c, rtol=0, atol=1e-18)
    S = sensitivity_with_cross("moving_bridge", batch.axes, batch.probe_offset)
    ref = np.einsum("nij,tnj->tni", S, c)
    got = pe.evaluate(real, batch)
    assert got.shape == (trials, n, 3)
    np.testing.assert_allclose(got, ref, rtol=0, atol=ATOL)
    # contact by contact: the same values (a batch's plan does not mix contacts)
    _contact_by_contact(pe, real, batch, got)


def test_tables_stats_match_np_interp_on_any_leading_shape(tables):
    q = np.random.default_rng(3).uniform([0.0, 0.0, 0.08], [0.5, 0.3, 0.38], (2, 3, 3))
    mean, std = tables.stats(q)
    assert mean.shape == std.shape == (2, 3, 21)
    for a, k in zip("xyz", range(3), strict=True):
        for j, name in enumerate(P.AXIS_COMPONENTS[a]):
            col = P.COMPONENTS.index(name)
            np.testing.assert_allclose(mean[..., col], np.interp(q[..., k], tables.grid[a], tables.mean[a][:, j]),
                                       rtol=0, atol=1e-20)
            np.testing.assert_allclose(std[..., col], np.interp(q[..., k], tables.grid[a], tables.std[a][:, j]),
                                       rtol=0, atol=1e-20)


def test_blocks_are_the_spawned_children_of_the_seed():
    real = SeededRealization(seed=(11, 22, 33, 44), trials=5)
    children = np.random.SeedSequence([11, 22, 33, 44]).spawn(3)
    got = list(blocks(real, 2))
    assert [(a, b) for a, b, _ in got] == [(0, 2), (2, 4), (4, 5)]
    for (_, _, rng), child in zip(got, children, strict=True):
        np.testing.assert_array_equal(rng.standard_normal(4), np.random.default_rng(child).standard_normal(4))


def test_interp_weights_still_rejects_nan_and_positions_outside():
    g = np.array([0.0, 0.1, 0.2])
    with pytest.raises(ValueError, match="axis x: position contains NaN or inf"):
        interp_weights(g, [0.05, np.nan], "axis x")
    with pytest.raises(ValueError, match=r"axis x = 0.3 m is outside the grid \[0, 0.2\] m"):
        interp_weights(g, [0.05, 0.3], "axis x")
    i0, i1, w = interp_weights(g, np.array([0.2 + 5e-10, -5e-10, 0.15]), "axis x")  # within tolerance: clamped
    assert i0.tolist() == [1, 0, 1] and i1.tolist() == [2, 1, 2]
    np.testing.assert_allclose(w, [1.0, 0.0, 0.5], rtol=0, atol=1e-15)


# ----------------------------------------------------------------------------- volumetric map

@pytest.mark.parametrize("trials,n", SIZES)
def test_gravity_map_evaluate_matches_scipy_trilinear_and_np_cross(gravity_map, trials, n):
    m = gravity_map
    vm = VolumetricMapErrors(m)
    batch = contacts(n, seed=7 * trials + n)
    grid = (m.x, m.y, m.z)
    disp = RegularGridInterpolator(grid, m.displacement)(batch.axes)
    rot = RegularGridInterpolator(grid, m.rotation)(batch.axes)
    ref = disp + np.cross(rot, batch.probe_offset)
    got = vm.evaluate(vm.sample(np.random.default_rng(1), trials), batch)
    assert got.shape == (trials, n, 3)
    np.testing.assert_allclose(got, np.broadcast_to(ref, (trials, n, 3)), rtol=0, atol=ATOL)


# ----------------------------------------------------------------------------- probe

def probe_reference(pe: ProbeErrors, seed: int, trials: int, batch: ContactBatch) -> np.ndarray:
    """E_p d per trial and contact: scipy rotations, ring look-ups and node draws one by one."""
    out = np.zeros((trials, batch.n, 3))
    for c in range(batch.n):
        R = Rotation.from_euler("ZY", [batch.b_deg[c], -batch.a_deg[c]], degrees=True).as_matrix()
        v = R.T @ (batch.R_MH.T @ batch.direction[c])
        lat, lon = np.arctan2(v[2], np.hypot(v[0], v[1])), np.arctan2(v[1], v[0])
        lon = np.pi if lon <= -np.pi else lon
        e = np.zeros(trials)
        for k, wk in zip(*pe.maps.weights(batch.stylus_length[c], batch.a_deg[c]), strict=True):
            m = pe.maps.maps[k]
            la = min(max(lat, m.latitude[0]), m.latitude[-1])
            i = min(max(int(np.searchsorted(m.latitude, la, side="right")) - 1, 0), m.latitude.size - 2)
            t = (la - m.latitude[i]) / (m.latitude[i + 1] - m.latitude[i])

            def node_value(node, m=m, k=k):
                z = np.random.default_rng([seed, int(k), int(node)]).standard_normal(trials)
                return m.node_mean[node] + m.node_std[node] * z

            for ring, wr in ((i, 1.0 - t), (i + 1, t)):
                lons, start = m.longitude[ring], int(m._offset[ring])
                if lons.size == 1:
                    e += wk * wr * node_value(start)
                    continue
                below = [j for j in range(lons.size) if lons[j] <= lon]
                j0 = below[-1] if below else lons.size - 1
                j1 = (j0 + 1) % lons.size
                x0 = lons[j0] - (2 * np.pi if not below else 0.0)
                x1 = lons[j1] + (2 * np.pi if j1 == 0 and below else 0.0)
                s = (lon - x0) / (x1 - x0)
                e += wk * wr * ((1.0 - s) * node_value(start + j0) + s * node_value(start + j1))
        out[:, c] = e[:, None] * batch.direction[c]
    return out


@pytest.mark.parametrize("trials,n", SIZES)
def test_probe_evaluate_matches_ring_by_ring_reference(tp2_maps, trials, n):
    pe = ProbeErrors(tp2_maps, outside="clamp")
    batch = contacts(n, seed=3 * trials + n)
    real = pe.sample(np.random.default_rng(n), trials)
    got = pe.evaluate(real, batch)
    assert got.shape == (trials, n, 3)
    np.testing.assert_allclose(got, probe_reference(pe, real.seed, trials, batch), rtol=0, atol=ATOL)
    # again contact by contact, now from the kept node draws: the same values
    _contact_by_contact(pe, real, batch, got)


def test_probe_evaluate_across_the_longitude_seam(tp2_maps):
    """Directions between a ring's last and first node (longitude near +-180 deg) and at the pole."""
    pe = ProbeErrors(tp2_maps, outside="clamp")
    lat = np.deg2rad([-30.0, -30.0, -62.0, -62.0, -89.999, -90.0, -10.0])
    lon = np.deg2rad([-179.7, -160.0, -170.0, -178.5, 60.0, 0.0, 180.0])
    d = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=1)
    n = len(d)
    batch = ContactBatch(tip_center=np.zeros((n, 3)) + 0.2, axes=np.zeros((n, 3)) + [0.2, 0.2, 0.23],
                         direction=d, a_deg=0.0, b_deg=0.0, stylus_length=0.03, tip_diameter=0.002)
    ring = tp2_maps.maps[0].longitude[3]  # -45 deg: nodes -168 .. 180 deg
    assert ring[0] > lon[0]  # the first queries fall between the last and the first node
    real = pe.sample(np.random.default_rng(2), 3)
    np.testing.assert_allclose(pe.evaluate(real, batch), probe_reference(pe, real.seed, 3, batch), rtol=0, atol=ATOL)


def test_kept_draws_stay_right_past_the_cache_size(tables, tp2_maps, monkeypatch):
    """More realizations than the caches hold (they start afresh): every value as a fresh contributor's."""
    from avcmm_drake.metrology.errors import probe as PR

    monkeypatch.setattr(P, "DRAW_CACHE_SIZE", 2)
    monkeypatch.setattr(PR, "NODE_CACHE_SIZE", 3)
    batch = contacts(3, seed=4)
    kept = (P.ParametricErrors("moving_bridge", tables), ProbeErrors(tp2_maps, outside="clamp"))
    rng = np.random.default_rng(9)
    reals = [[c.sample(rng, 2) for c in kept] for _ in range(5)]
    for _ in range(2):
        for r in reals:
            fresh = (P.ParametricErrors("moving_bridge", tables), ProbeErrors(tp2_maps, outside="clamp"))
            for c, f, part in zip(kept, fresh, r, strict=True):
                np.testing.assert_allclose(c.evaluate(part, batch), f.evaluate(part, batch), rtol=0, atol=ATOL)
    assert len(kept[0]._draw_cache) <= 2 and len(kept[1]._node_cache) <= 3
