"""A ProMP on disk: one ``.npz`` file of its basis, ridge, regulariser and weight
distribution, written atomically and read back with every key checked.

The keys are ``format`` (``"taskverify.ProMP"``), ``version``, ``n_dims``, ``n_basis``,
``ridge``, ``cov_reg``, ``width``, ``centers``, ``n_demos``, ``weight_mean`` and
``weight_cov``; :meth:`~taskverify.motion.promp.ProMP.save` and
:meth:`~taskverify.motion.promp.ProMP.load` are the entry points.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from taskverify.errors import InputError

if TYPE_CHECKING:
    from taskverify.motion.promp import ProMP

FORMAT = "taskverify.ProMP"
FORMAT_VERSION = 1


def write_promp(promp: ProMP, path: str | os.PathLike) -> None:
    """Write ``promp`` (fitted) to ``path`` as given, atomically: under a temporary name
    next to it, then moved into place, so ``path`` never holds a half-written file."""
    target = Path(path)
    arrays = {
        "format": np.array(FORMAT),
        "version": np.array(FORMAT_VERSION),
        "n_dims": np.array(promp.n_dims),
        "n_basis": np.array(promp.n_basis),
        "ridge": np.array(promp.ridge),
        "cov_reg": np.array(promp.cov_reg),
        "width": np.array(promp.width),
        "centers": np.array(promp.centers),
        "n_demos": np.array(promp.n_demos),
        "weight_mean": np.array(promp.weight_mean),
        "weight_cov": np.array(promp.weight_cov),
    }
    handle = tempfile.NamedTemporaryFile(
        dir=target.parent, prefix=f".{target.name}.", suffix=".tmp", delete=False
    )
    try:
        with handle:
            np.savez(handle, **arrays)
        os.replace(handle.name, target)
    except BaseException:
        Path(handle.name).unlink(missing_ok=True)
        raise


class PrompFile:
    """The arrays of a file written by :func:`write_promp`, read whole; every failure is
    an :class:`~taskverify.errors.InputError` naming the file and the key.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.npz`` file (missing or unreadable: InputError).
    """

    def __init__(self, path: str | os.PathLike):
        self.path = path
        try:
            with np.load(path, allow_pickle=False) as data:
                self._arrays = {key: data[key] for key in data.files}
        except FileNotFoundError:
            raise InputError(path, "no such file") from None
        except Exception as exc:  # zipfile, zlib and NumPy's format readers raise many kinds
            raise InputError(path, f"is not a readable .npz file ({exc})") from None

    def get(self, key: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
        """The array under ``key``: present, numeric, of ``shape`` (if given), finite."""
        path = self.path
        if key not in self._arrays:
            raise InputError(path, "missing key", key)
        value = self._arrays[key]
        if key == "format":
            return value
        if value.dtype.kind not in "biuf":
            raise InputError(path, f"must be numeric, got dtype {value.dtype}", key)
        if shape is not None and value.shape != shape:
            raise InputError(path, f"has shape {value.shape}, expected {shape}", key)
        if not np.all(np.isfinite(value)):
            raise InputError(path, "has non-finite values", key)
        return value

    def sizes(self) -> tuple[int, int]:
        """``(n_dims, n_basis)``, after checking the format and version."""
        path = self.path
        fmt = self.get("format")
        if fmt.shape != () or str(fmt) != FORMAT:
            raise InputError(path, f"is not a {FORMAT} file (format={fmt!r})", "format")
        version = int(self.get("version", ()))
        if version != FORMAT_VERSION:
            raise InputError(path, f"unsupported version {version}", "version")
        n_dims = int(self.get("n_dims", ()))
        n_basis = int(self.get("n_basis", ()))
        if n_dims < 1 or n_basis < 1:
            raise InputError(path, f"n_dims={n_dims}, n_basis={n_basis} must be >= 1", "n_dims")
        return n_dims, n_basis

    def weights(self, n_weights: int) -> tuple[np.ndarray, np.ndarray]:
        """The weight mean (n_weights,) and covariance (n_weights, n_weights), float64;
        the covariance symmetric and positive semi-definite."""
        path = self.path
        mean = self.get("weight_mean", (n_weights,)).astype(float)
        cov = self.get("weight_cov", (n_weights, n_weights)).astype(float)
        if not np.allclose(cov, cov.T, rtol=1e-10, atol=1e-14):
            raise InputError(path, "is not symmetric", "weight_cov")
        eig = np.linalg.eigvalsh(cov)
        if eig.min() < -1e-9 * max(1.0, float(np.abs(eig).max())):
            # a covariance with a negative variance would make conditioning and sampling
            # produce NaN far from here
            raise InputError(
                path, f"is not positive semi-definite (eigenvalue {eig.min():.3g})", "weight_cov"
            )
        return mean, cov
