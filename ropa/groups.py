"""The column layout of X: modalities (one descriptor on one sensor) and sensors.

Modality j owns a contiguous block of columns, in the order given; a sensor is the
union of its modalities' blocks (its columns need not be contiguous). Every column sits
in exactly one modality and one sensor, so the diagonal matrices D^i and D_hat^i of
Algorithm 1 are constant on each modality block: m scalars per class describe both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GroupLayout:
    names: tuple[str, ...]          # modality names, in column order
    sensor_of: tuple[str, ...]      # the sensor of each modality
    widths: tuple[int, ...]         # columns per modality
    sensors: tuple[str, ...]        # sensor names in order of first appearance

    @classmethod
    def from_modalities(cls, modalities, d: int | None = None) -> "GroupLayout":
        """Validate ``[(name, sensor, width), ...]``; ``d`` is the number of columns of X."""
        if modalities is None or len(modalities) == 0:
            raise ValueError("modalities: need at least one (name, sensor, width) entry")
        names, sensor_of, widths = [], [], []
        for k, entry in enumerate(modalities):
            try:
                name, sensor, width = entry
            except (TypeError, ValueError):
                raise ValueError(f"modalities[{k}]: expected (name, sensor, width), got {entry!r}") from None
            if isinstance(width, (bool, np.bool_)) or not isinstance(width, (int, np.integer)):
                raise ValueError(f"modality {name!r}: width must be an integer, got {width!r}")
            if int(width) <= 0:
                raise ValueError(f"modality {name!r}: width {int(width)}, must be at least 1")
            names.append(str(name))
            sensor_of.append(str(sensor))
            widths.append(int(width))
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"modalities: duplicate names {', '.join(dup)}")
        if d is not None and sum(widths) != d:
            raise ValueError(f"modalities: widths sum to {sum(widths)} but X has {d} columns")
        sensors = tuple(dict.fromkeys(sensor_of))
        return cls(tuple(names), tuple(sensor_of), tuple(widths), sensors)

    # --- derived indices -------------------------------------------------------------
    @property
    def d(self) -> int:
        return sum(self.widths)

    @property
    def n_modalities(self) -> int:
        return len(self.names)

    @property
    def n_sensors(self) -> int:
        return len(self.sensors)

    @property
    def starts(self) -> np.ndarray:
        """First column of each modality block."""
        return np.concatenate([[0], np.cumsum(self.widths)[:-1]]).astype(np.intp)

    @property
    def sensor_index(self) -> np.ndarray:
        """(m,) the sensor number of each modality."""
        return np.array([self.sensors.index(s) for s in self.sensor_of], dtype=np.intp)

    @property
    def membership(self) -> np.ndarray:
        """(l, m) 0/1 matrix: sensor k contains modality j."""
        M = np.zeros((self.n_sensors, self.n_modalities))
        M[self.sensor_index, np.arange(self.n_modalities)] = 1.0
        return M

    def slices(self) -> list[slice]:
        return [slice(int(a), int(a) + w) for a, w in zip(self.starts, self.widths)]

    def sensor_columns(self, k: int) -> np.ndarray:
        """Column indices of sensor k (the union of its modality blocks)."""
        return np.concatenate([np.arange(s.start, s.stop) for s, j in zip(self.slices(), self.sensor_index) if j == k])

    # --- group norms -----------------------------------------------------------------
    def modality_sq_norms(self, W: np.ndarray) -> np.ndarray:
        """Squared L2 norm of each modality block of each column: (d,) -> (m,), (d, c) -> (m, c)."""
        return np.add.reduceat(W * W, self.starts, axis=0)

    def sensor_sq_norms(self, modality_sq: np.ndarray) -> np.ndarray:
        """Squared L2 norm per sensor from the per-modality ones: (m, ...) -> (l, ...)."""
        return np.tensordot(self.membership, modality_sq, axes=1)

    def expand(self, per_modality: np.ndarray) -> np.ndarray:
        """Repeat one value per modality over its columns: (m, ...) -> (d, ...)."""
        return np.repeat(per_modality, self.widths, axis=0)

    def as_list(self) -> list[tuple[str, str, int]]:
        return list(zip(self.names, self.sensor_of, self.widths))


def row_shares(M: np.ndarray) -> np.ndarray:
    """Each row of M (group norms, one column per group) scaled to sum to one; a zero row stays zero."""
    tot = M.sum(axis=1, keepdims=True)
    return np.divide(M, tot, out=np.zeros_like(M), where=tot > 0)
