"""Gridded volumetric error maps (thesis 4.4.1.2, 5.5.4.1), numpy only.

A map gives the displacement of the probe head (actual minus nominal, metres,
in machine coordinates M) at the nodes of a rectangular grid over the measuring
volume, indexed by the axis readouts (x, y, z), as the thesis's FEA map is.
Values between nodes are trilinear interpolations, exact at the nodes.  An
optional standard deviation per node and direction makes the map random.

File format (CSV, ``avcmm-volumetric-map`` version 1)::

    # format: avcmm-volumetric-map 1
    # nodes: 10 x 6 x 6
    # source: free text (provenance)
    # generator: errormaps/fn503/make_gravity_map.py
    x,y,z,dx,dy,dz[,sx,sy,sz][,rx,ry,rz]
    m,m,m,m,m,m[,m,m,m][,rad,rad,rad]
    0.001,0.001,0.001,1.2e-07,...

Lines starting with ``#`` are ``key: value`` metadata; ``nodes`` (required) declares the
grid's node counts ``NX x NY x NZ``, so that a file cut short, even exactly at the end of an
x slab (which leaves a smaller but complete grid), is an error naming what is missing.  The
first other line
names the columns, the second gives their units (``m`` for positions,
displacements and standard deviations, ``rad`` for rotations; nothing else is
accepted: SI files).  Rows list every node once, in C order: x slowest, z
fastest, each ascending.  Optional: ``sx sy sz``, the standard deviations of
``dx dy dz``; ``rx ry rz``, the small rotation of the probe head (ram) relative
to the table, which moves a tip at probe offset p by ``r x p`` in addition to
the displacement of the reference point (the thesis's map has displacements only).

Correlation modes of :class:`VolumetricMapErrors` (only when the map has a
standard deviation; otherwise the map is a deterministic, systematic error):
``independent`` draws, at each contact, ``mean + std * N(0, 1)`` per direction
(the thesis; the draws are keyed by the contact's axis readouts, so one-by-one
and batch evaluation agree); ``per_machine`` draws one field per trial on the nodes, a Gaussian
process with squared-exponential correlation of length ``correlation_length``
along each axis (separable), and interpolates it trilinearly.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from avcmm_drake.metrology.errors._gp import (
    SeededRealization,
    blocks,
    check_coverage,
    draw_realization,
    interp_weights,
    point_normals,
    se_sqrt,
    validate_grid,
)
from avcmm_drake.metrology.errors.base import ContactBatch

__all__ = ["VolumetricMap", "VolumetricMapErrors"]

#: Largest |value| a map may hold: CMM volumetric errors are micrometres to tens of
#: micrometres, rotations microradians to tens of them; beyond these a unit is wrong.
PLAUSIBLE_DISPLACEMENT = 1e-3  # m
PLAUSIBLE_ROTATION = 1e-2  # rad
_FORMAT = "avcmm-volumetric-map 1"
_COLUMNS = ("x", "y", "z", "dx", "dy", "dz")
_STD_COLUMNS = ("sx", "sy", "sz")
_ROT_COLUMNS = ("rx", "ry", "rz")
_LAYOUTS = {
    _COLUMNS: (False, False),
    _COLUMNS + _STD_COLUMNS: (True, False),
    _COLUMNS + _ROT_COLUMNS: (False, True),
    _COLUMNS + _STD_COLUMNS + _ROT_COLUMNS: (True, True),
}



def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross(a, b)`` of (..., 3) arrays, component by component: the same products and
    differences (hence the same bits), without np.cross's wrapper (~30 us on a few vectors)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out

@dataclass(frozen=True)
class VolumetricMap:
    """Displacement (and optional standard deviation) on a grid over the volume.

    Attributes
    ----------
    x, y, z : (nx,), (ny,), (nz,) strictly increasing axis readouts of the nodes (m).
    displacement : (nx, ny, nz, 3) actual minus nominal position (m).
    std : (nx, ny, nz, 3) standard deviation of each displacement (m), or None.
    rotation : (nx, ny, nz, 3) small rotation vector of the probe head relative to the
        table (rad), or None.
    source : str, the file or provenance, used in every message.
    metadata : dict of the file's ``# key: value`` lines.

    Examples
    --------
    >>> g = np.array([0.0, 1.0])
    >>> d = np.zeros((2, 2, 2, 3)); d[1, :, :, 0] = 1e-6
    >>> VolumetricMap(g, g, g, d).displacement_at([0.25, 0.5, 0.5]).tolist()
    [2.5e-07, 0.0, 0.0]
    """

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    displacement: np.ndarray
    std: np.ndarray | None = None
    rotation: np.ndarray | None = None
    source: str = "VolumetricMap"
    metadata: dict | None = None

    def __post_init__(self):
        src = self.source
        set_ = object.__setattr__
        for name in ("x", "y", "z"):
            g = validate_grid(getattr(self, name), f"{src}: grid {name}")
            g.setflags(write=False)
            set_(self, name, g)
        shape = (self.x.size, self.y.size, self.z.size, 3)
        for name in ("displacement", "std", "rotation"):
            value = getattr(self, name)
            if value is None and name != "displacement":
                continue
            v = np.array(value, dtype=float)
            if v.shape != shape:
                raise ValueError(
                    f"{src}: {name} has shape {v.shape}; expected {shape} (nx, ny, nz, 3)"
                )
            bad = ~np.isfinite(v)
            if np.any(bad):
                i, j, k, c = np.argwhere(bad)[0]
                raise ValueError(
                    f"{src}: {name}[{i}, {j}, {k}, {c}] is {v[i, j, k, c]} at node "
                    f"({self.x[i]}, {self.y[j]}, {self.z[k]}) m; expected a finite value"
                )
            if name == "std" and np.any(v < 0):
                i, j, k, c = np.argwhere(v < 0)[0]
                raise ValueError(
                    f"{src}: std[{i}, {j}, {k}, {c}] is {v[i, j, k, c]}; expected >= 0"
                )
            v.setflags(write=False)
            set_(self, name, v)
        set_(self, "metadata", dict(self.metadata or {}))

    def weights(self, p):
        """Corner indices and trilinear weights of readouts ``p`` (..., 3).

        Returns
        -------
        idx : tuple of three (..., 2) int arrays (lower and upper node per axis)
        w : (..., 2, 2, 2) weights summing to 1

        Raises
        ------
        ValueError
            If a readout is outside the grid; the message names the coordinate and the file.
        """
        p = np.asarray(p, dtype=float)
        if p.ndim < 1 or p.shape[-1] != 3:
            raise ValueError(f"{self.source}: positions must have shape (..., 3); got {p.shape}")
        idx, ws = [], []
        for k, grid in enumerate((self.x, self.y, self.z)):
            i0, i1, w = interp_weights(grid, p[..., k], f"{self.source}: {'xyz'[k]}")
            # (..., 2) pairs filled in place (np.stack's overhead dominates for a few contacts)
            pair = np.empty(i0.shape + (2,), dtype=i0.dtype)
            pair[..., 0], pair[..., 1] = i0, i1
            weight = np.empty(w.shape + (2,))
            weight[..., 0], weight[..., 1] = 1 - w, w
            idx.append(pair)
            ws.append(weight)
        w = ws[0][..., :, None, None] * ws[1][..., None, :, None] * ws[2][..., None, None, :]
        return tuple(idx), w

    @staticmethod
    def _gather(field: np.ndarray, idx, w) -> np.ndarray:
        """Trilinear combination of ``field[..., nx, ny, nz, 3]`` (leading dims allowed)."""
        ix, iy, iz = idx
        ix, iy, iz = ix[..., :, None, None], iy[..., None, :, None], iz[..., None, None, :]
        corners = field[..., ix, iy, iz, :]
        return np.einsum("...abcd,...abc->...d", corners, w)

    def displacement_at(self, p) -> np.ndarray:
        """Trilinearly interpolated displacement (m) at readouts ``p`` (..., 3)."""
        idx, w = self.weights(p)
        return self._gather(self.displacement, idx, w)

    def rotation_at(self, p) -> np.ndarray:
        """Trilinearly interpolated rotation (rad); zeros if the map has none."""
        idx, w = self.weights(p)
        if self.rotation is None:
            return np.zeros(np.shape(p))
        return self._gather(self.rotation, idx, w)

    def std_at(self, p) -> np.ndarray:
        """Trilinearly interpolated standard deviation (m); zeros if the map has none."""
        idx, w = self.weights(p)
        if self.std is None:
            return np.zeros(np.shape(p))
        return self._gather(self.std, idx, w)

    @classmethod
    def load(cls, path) -> VolumetricMap:
        """Read a map file (see the module docstring for the format).

        Raises
        ------
        ValueError
            Naming the file and the line or field: unknown format or units, wrong
            columns, a value that is not a finite number, a missing or wrong ``# nodes``
            line, fewer or more rows than it declares (a truncated file), rows that do not
            form the declared complete ascending grid, or a negative standard deviation.
        """
        path = Path(path)
        src = str(path)
        meta, meta_lines, header, units, rows = {}, {}, None, None, []
        with path.open(newline="") as fh:
            for lineno, row in enumerate(csv.reader(fh), start=1):
                if not row or not "".join(row).strip():
                    continue
                if row[0].lstrip().startswith("#"):
                    key, _, value = ",".join(row).lstrip()[1:].partition(":")
                    meta[key.strip()] = value.strip()
                    meta_lines[key.strip()] = lineno
                    continue
                cells = [c.strip() for c in row]
                if header is None:
                    header = cells
                    if tuple(header) not in _LAYOUTS:
                        raise ValueError(
                            f"{src}: line {lineno}: columns {header}; expected "
                            f"{list(_COLUMNS)} optionally followed by {list(_STD_COLUMNS)} "
                            f"and/or {list(_ROT_COLUMNS)}"
                        )
                elif units is None:
                    units = cells
                    for col, unit in zip(header, units, strict=False):
                        expected = "rad" if col in _ROT_COLUMNS else "m"
                        if unit != expected:
                            raise ValueError(
                                f"{src}: line {lineno}: unit {unit!r} of column {col!r} is not "
                                f"supported; expected {expected!r}"
                            )
                    if len(units) != len(header):
                        raise ValueError(
                            f"{src}: line {lineno}: {len(units)} units for {len(header)} columns"
                        )
                else:
                    if len(cells) != len(header):
                        raise ValueError(
                            f"{src}: line {lineno}: {len(cells)} values; expected {len(header)}"
                        )
                    values = []
                    for col, cell in zip(header, cells, strict=True):
                        try:
                            v = float(cell)
                        except ValueError:
                            v = None
                        if v is None or not np.isfinite(v):
                            raise ValueError(
                                f"{src}: line {lineno}: column {col!r} = {cell!r}; "
                                "expected a finite number"
                            )
                        values.append(v)
                    rows.append((lineno, values))
        if meta.get("format") != _FORMAT:
            raise ValueError(f"{src}: format={meta.get('format')!r}; expected {_FORMAT!r}")
        if header is None or units is None or not rows:
            raise ValueError(f"{src}: no column line, units line or data rows")
        data = np.array([v for _, v in rows])
        lines = [n for n, _ in rows]
        declared, where = _declared_nodes(src, meta.get("nodes"), meta_lines.get("nodes"))
        n_declared = int(np.prod(declared))
        if data.shape[0] != n_declared:
            last = ", ".join(f"{v:g}" for v in data[-1, :3])
            k = abs(n_declared - data.shape[0])
            what = (f"{k} node{'s' * int(k != 1)} missing (the file is cut short or rows were lost)"
                    if data.shape[0] < n_declared else f"{k} row{'s' * int(k != 1)} too many")
            raise ValueError(
                f"{src}: line {lines[-1]}: the data end after {data.shape[0]} rows at node ({last}), but "
                f"{where} declares {n_declared}: {what}"
            )
        grids = [np.unique(data[:, k]) for k in range(3)]
        shape = tuple(g.size for g in grids)
        if data.shape[0] != np.prod(shape):
            raise ValueError(
                f"{src}: {data.shape[0]} rows do not form a complete grid of "
                f"{shape[0]} x {shape[1]} x {shape[2]} = {np.prod(shape)} nodes"
            )
        if shape != declared:
            raise ValueError(
                f"{src}: the rows form a grid of {shape[0]} x {shape[1]} x {shape[2]} nodes; {where} "
                f"declares {declared[0]} x {declared[1]} x {declared[2]} (x, y, z)"
            )
        mesh = np.stack(np.meshgrid(*grids, indexing="ij"), axis=-1).reshape(-1, 3)
        wrong = np.any(data[:, :3] != mesh, axis=1)
        if np.any(wrong):
            r = int(np.argmax(wrong))
            raise ValueError(
                f"{src}: line {lines[r]}: node ({', '.join(f'{v:g}' for v in data[r, :3])}) "
                f"breaks the ascending grid order (x slowest, z fastest); expected node "
                f"({', '.join(f'{v:g}' for v in mesh[r])}) - the grid must be monotone"
            )
        for k, col in enumerate(header[3:], start=3):
            limit = PLAUSIBLE_ROTATION if col in _ROT_COLUMNS else PLAUSIBLE_DISPLACEMENT
            bad = np.flatnonzero(np.abs(data[:, k]) > limit)
            if bad.size:
                r = int(bad[0])
                unit = "rad" if col in _ROT_COLUMNS else "m"
                raise ValueError(
                    f"{src}: line {lines[r]}: column {col!r} = {data[r, k]:g} {unit} is implausible for a "
                    f"CMM error map (more than {limit:g} {unit}); is the file in micrometres "
                    f"(microradians) with the unit {unit}?"
                )
        has_std, has_rot = _LAYOUTS[tuple(header)]
        disp = data[:, 3:6].reshape(shape + (3,))
        std = data[:, 6:9].reshape(shape + (3,)) if has_std else None
        rot = data[:, -3:].reshape(shape + (3,)) if has_rot else None
        return cls(*grids, disp, std, rot, source=src, metadata=meta)

    def save(self, path, **metadata) -> None:
        """Write the map in the format of :meth:`load`; ``metadata`` become ``#`` lines."""
        cols = _COLUMNS + (_STD_COLUMNS if self.std is not None else ())
        cols += _ROT_COLUMNS if self.rotation is not None else ()
        mesh = np.stack(np.meshgrid(self.x, self.y, self.z, indexing="ij"), axis=-1)
        parts = [mesh.reshape(-1, 3), self.displacement.reshape(-1, 3)]
        for extra in (self.std, self.rotation):
            if extra is not None:
                parts.append(extra.reshape(-1, 3))
        data = np.concatenate(parts, axis=1)
        metadata = {**metadata, "nodes": f"{self.x.size} x {self.y.size} x {self.z.size}"}
        with Path(path).open("w") as fh:
            fh.write(f"# format: {_FORMAT}\n")
            for key, value in metadata.items():
                fh.write(f"# {key}: {value}\n")
            units = ["rad" if c in _ROT_COLUMNS else "m" for c in cols]
            fh.write(",".join(cols) + "\n" + ",".join(units) + "\n")
            for row in data:
                cells = [repr(float(v)) for v in row[:3]] + [f"{v:.9e}" for v in row[3:]]
                fh.write(",".join(cells) + "\n")


def _declared_nodes(src: str, value: str | None, lineno: int | None) -> tuple[tuple[int, int, int], str]:
    """The node counts of the ``# nodes: NX x NY x NZ`` line and how to cite it."""
    if value is None:
        raise ValueError(
            f"{src}: no '# nodes: NX x NY x NZ' line; expected the grid's node counts in the header "
            "(they tell a complete file from one cut short at a slab boundary)"
        )
    parts = [t.strip() for t in value.lower().split("x")]
    if len(parts) != 3 or not all(t.isdigit() and int(t) > 0 for t in parts):
        raise ValueError(
            f"{src}: line {lineno}: nodes={value!r}; expected 'NX x NY x NZ', three positive integers"
        )
    counts = tuple(int(t) for t in parts)
    return counts, f"'nodes: {counts[0]} x {counts[1]} x {counts[2]}' (line {lineno})"


class VolumetricMapErrors:
    """Error contributor from a :class:`VolumetricMap`, indexed by each contact's axes.

    Parameters
    ----------
    volumetric_map : VolumetricMap
    correlation : {"per_machine", "independent"}
        See the module docstring; irrelevant (same result) for a map without std.
    correlation_length : float
        Squared-exponential correlation length (m) of ``per_machine`` along each axis.
    scale : float
        Multiplies mean, std and rotation (1 = as in the file; 0 = off, exactly zero).
    include_rotation : bool
        Add ``rotation x probe_offset`` (deterministic) when the map has rotations;
        False evaluates the displacement of the reference point only, as the thesis.

    Examples
    --------
    >>> g = np.array([0.0, 1.0])
    >>> m = VolumetricMap(g, g, g, np.full((2, 2, 2, 3), 1e-6))
    >>> c = ContactBatch(tip_center=[[0.5, 0.5, 0.4]], axes=[[0.5, 0.5, 0.5]],
    ...                  direction=[[1.0, 0, 0]], a_deg=0, b_deg=0,
    ...                  stylus_length=0.1, tip_diameter=0.002)
    >>> e = VolumetricMapErrors(m)
    >>> e.evaluate(e.sample(np.random.default_rng(0), 2), c).shape
    (2, 1, 3)
    """

    name = "volumetric_map"
    #: Trials per random block (a per_machine block holds the node field of each trial).
    chunk_trials = 1024

    def __init__(
        self,
        volumetric_map: VolumetricMap,
        *,
        correlation: str = "per_machine",
        correlation_length: float = 0.1,
        scale: float = 1.0,
        include_rotation: bool = True,
    ):
        if not isinstance(volumetric_map, VolumetricMap):
            raise TypeError(
                f"volumetric_map must be a VolumetricMap; got {type(volumetric_map).__name__}"
            )
        if correlation not in ("per_machine", "independent"):
            raise ValueError(
                f"correlation={correlation!r} is unknown; expected 'per_machine' or 'independent'"
            )
        if not (np.isfinite(scale) and scale >= 0):
            raise ValueError(f"scale={scale!r} must be a finite number >= 0")
        self.map = volumetric_map
        self.correlation = correlation
        self.correlation_length = float(correlation_length)
        self.scale = float(scale)
        self.include_rotation = bool(include_rotation)
        self._random = volumetric_map.std is not None and self.scale > 0
        self._disp_rot = None
        if self.include_rotation and volumetric_map.rotation is not None:
            self._disp_rot = np.concatenate([volumetric_map.displacement, volumetric_map.rotation], axis=-1)
            self._disp_rot.setflags(write=False)
        if self._random and correlation == "per_machine":
            self._sqrt = [se_sqrt(g, self.correlation_length) for g in
                          (volumetric_map.x, volumetric_map.y, volumetric_map.z)]  # fmt: skip
        elif correlation == "per_machine":
            se_sqrt(np.zeros(1), self.correlation_length)  # validates the length

    def sample(self, rng: np.random.Generator, trials: int) -> SeededRealization:
        """Draw the seed of ``trials`` realizations from ``rng``."""
        return draw_realization(rng, trials)

    @property
    def sources(self) -> tuple[str, ...]:
        """The file (or provenance) of the map."""
        return (self.map.source,)

    def check_coverage(self, contacts: ContactBatch) -> None:
        """Raise ``ValueError`` (file, needed and covered range) if a contact's axes leave the grid."""
        check_coverage((self.map.x, self.map.y, self.map.z), contacts.axes, self.map.source)

    def evaluate(self, realization: SeededRealization, contacts: ContactBatch) -> np.ndarray:
        """Map displacement at every contact in every trial, (trials, n, 3) metres."""
        m = self.map
        idx, w = m.weights(contacts.axes)
        if self._disp_rot is not None:  # displacement and rotation in one gather
            both = m._gather(self._disp_rot, idx, w)
            mean = self.scale * both[..., :3]
            rot = self.scale * both[..., 3:]
            mean = mean + _cross(rot, contacts.probe_offset)
        else:
            mean = self.scale * m._gather(m.displacement, idx, w)
        out = np.empty((realization.trials, contacts.n, 3))
        out[:] = mean
        if not self._random:
            return out
        if self.correlation == "independent":
            std = self.scale * m._gather(m.std, idx, w)
            for start, stop, z in point_normals(
                realization, self.chunk_trials, contacts.axes, 3
            ):
                out[start:stop] += std * z
            return out
        # Only the rows of the Kronecker square root at the nodes the contacts touch
        # are needed: the field there is (Lx[u] x Ly[v] x Lz[w]) z.
        used = [np.unique(i, return_inverse=True) for i in idx]
        Lx, Ly, Lz = (L[u] for L, (u, _) in zip(self._sqrt, used, strict=True))
        sub_idx = tuple(inv.reshape(i.shape) for (_, inv), i in zip(used, idx, strict=True))
        sub_std = m.std[np.ix_(used[0][0], used[1][0], used[2][0])]
        ranks = (Lx.shape[1], Ly.shape[1], Lz.shape[1], 3)
        for start, stop, rng in blocks(realization, self.chunk_trials):
            z = rng.standard_normal((stop - start,) + ranks)
            # (Lx x Ly x Lz) z as three batched matrix products, one axis at a time
            f = z.transpose(0, 4, 1, 2, 3) @ Lz.T  # (t, 3, rx, ry, uz)
            f = f.transpose(0, 1, 2, 4, 3) @ Ly.T  # (t, 3, rx, uz, uy)
            f = f.transpose(0, 1, 3, 4, 2) @ Lx.T  # (t, 3, uz, uy, ux)
            field = f.transpose(0, 4, 3, 2, 1)  # (t, ux, uy, uz, 3)
            out[start:stop] += self.scale * m._gather(sub_std * field, sub_idx, w)
        return out
