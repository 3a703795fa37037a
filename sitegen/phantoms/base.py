"""The phantom record, the recipe registry, and the parsing of catalog source strings."""

from __future__ import annotations

import contextvars
import dataclasses
import functools
import math
import inspect
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping
from urllib.parse import parse_qsl

import numpy as np

from ..errors import PhantomError

CELL_DTYPE = np.uint32


@dataclass(frozen=True)
class Phantom:
    """A synthetic crop and the ground truth it was built from.

    Attributes
    ----------
    recipe : str
        Name of the recipe that made it.
    params : mapping
        The recipe's parameters, defaults filled in.
    cells : (Z, Y, X) uint32 array
        Instance ids, 0 = no cell.
    ecs : (Z, Y, X) bool array
        Extracellular space.
    voxel_size_nm : (3,) tuple of float
        Native voxel size, z, y, x, in nm.
    offset_nm : (3,) tuple of float
        Physical position of the corner of voxel 0, z, y, x, in nm.
    truth : mapping
        Recipe-specific ground truth in the local frame (nm from the corner of voxel 0).
    """

    recipe: str
    params: Mapping[str, Any]
    cells: np.ndarray
    ecs: np.ndarray
    voxel_size_nm: tuple[float, float, float]
    offset_nm: tuple[float, float, float]
    truth: Mapping[str, Any] = field(default_factory=dict)

    @property
    def translation_nm(self) -> tuple[float, float, float]:
        """OME-NGFF translation: the centre of voxel 0, ``offset_nm + voxel_size_nm / 2`` (nm)."""
        return tuple(float(o + v / 2) for o, v in zip(self.offset_nm, self.voxel_size_nm))

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.cells.shape)


# --------------------------------------------------------------------------------------------
# Recipe registry and helpers


RECIPES: dict[str, Callable[..., Phantom]] = {}


def recipe(func: Callable[..., Phantom]) -> Callable[..., Phantom]:
    """Register ``func`` as a recipe under its name without the ``recipe_`` prefix.

    The registered function records its parameters, defaults filled in, in ``Phantom.params``.
    """
    name = func.__name__.removeprefix("recipe_")
    sig = inspect.signature(func)

    @functools.wraps(func)
    def wrapper(**kwargs: Any) -> Phantom:
        bound = sig.bind(**kwargs)
        bound.apply_defaults()
        try:
            result = func(**bound.arguments)
        except PhantomError as exc:
            raise PhantomError(f"phantom recipe {name!r}: {exc}") from None
        params = {k: _jsonable(v) for k, v in bound.arguments.items()}
        return dataclasses.replace(result, params=params)

    RECIPES[name] = wrapper
    return wrapper


def _voxel(voxel_nm: Any) -> tuple[float, float, float]:
    """Normalise a voxel size given as a number, a 'z,y,x' string (or one number as a string,
    for all three axes) or a 3-sequence."""
    if isinstance(voxel_nm, str):
        parts = [p for p in voxel_nm.replace("x", ",").split(",") if p.strip()]
        voxel_nm = [float(p) for p in parts]
        if len(voxel_nm) == 1:
            voxel_nm = voxel_nm[0]
    if np.isscalar(voxel_nm):
        voxel_nm = [float(voxel_nm)] * 3
    vox = tuple(float(v) for v in voxel_nm)
    if len(vox) != 3 or not all(v > 0 for v in vox):
        raise PhantomError(f"voxel_nm must be a positive number or three of them, got {voxel_nm!r}")
    return vox


#: The most voxels a phantom may have, 2^30: its cell ids and ECS mask alone take 5 GiB. A
#: catalog row that asks for more (a fine voxel over a wide extent) is refused when the catalog
#: is read, rather than filling the machine's memory in the middle of a build.
MAX_VOXELS = 2**30


class _ShapeKnown(Exception):
    """Raised by :func:`_shape_for` in a dry run (:func:`check_params`): the recipe has checked
    its parameters as far as its crop's shape, and allocated nothing."""

    def __init__(self, shape: tuple[int, int, int]):
        super().__init__(shape)
        self.shape = shape


_DRY_RUN: contextvars.ContextVar[bool] = contextvars.ContextVar("phantom_dry_run", default=False)


def _grid_shape(extent_nm: Any, vox: tuple[float, float, float]) -> tuple[int, int, int]:
    """Whole voxels nearest ``extent_nm`` per axis (at least one), unchecked: for a recipe's own
    rule on the shape, before it asks :func:`_shape_for`."""
    ext = np.broadcast_to(np.asarray(extent_nm, dtype=float), (3,))
    return tuple(int(max(1, round(e / v))) for e, v in zip(ext, vox))


def _shape_for(extent_nm: Any, vox: tuple[float, float, float]) -> tuple[int, int, int]:
    """The crop's shape, whole voxels nearest ``extent_nm``; every recipe asks for it after its
    own checks and before it allocates anything (which :func:`check_params` relies on)."""
    shape = _grid_shape(extent_nm, vox)
    voxels = math.prod(shape)
    if voxels > MAX_VOXELS:
        raise PhantomError(
            "the crop would be {} voxels ({:,}) at voxel_nm {}: more than the {:,} a phantom "
            "may have; give a coarser voxel_nm or a smaller extent".format(
                " x ".join(map(str, shape)), voxels, "x".join(f"{v:g}" for v in vox),
                MAX_VOXELS))
    if _DRY_RUN.get():
        raise _ShapeKnown(shape)
    return shape


def _centres(shape: tuple[int, int, int], vox: tuple[float, float, float]):
    """Open grids of voxel-centre coordinates (local nm), broadcastable to ``shape``."""
    z = (np.arange(shape[0]) + 0.5) * vox[0]
    y = (np.arange(shape[1]) + 0.5) * vox[1]
    x = (np.arange(shape[2]) + 0.5) * vox[2]
    return z[:, None, None], y[None, :, None], x[None, None, :]


def _offset(seed: int, vox: tuple[float, float, float]) -> tuple[float, float, float]:
    """A non-zero, seed-dependent crop corner (whole voxels, as in the bucket)."""
    rng = np.random.default_rng([seed, 7919])
    steps = rng.integers(100, 4000, size=3)
    return tuple(float(s * v) for s, v in zip(steps, vox))


def _subvoxel(seed: int, vox: tuple[float, float, float], jitter: bool) -> np.ndarray:
    """A seed-dependent sub-voxel shift of an analytic centre (nm), or zero."""
    if not jitter:
        return np.zeros(3)
    rng = np.random.default_rng([seed, 104729])
    return rng.uniform(-0.5, 0.5, size=3) * np.asarray(vox)


def _finish(name: str, cells: np.ndarray, ecs: np.ndarray, vox, seed: int, truth) -> Phantom:
    cells = np.ascontiguousarray(cells, dtype=CELL_DTYPE)
    ecs = np.ascontiguousarray(ecs, dtype=bool)
    return Phantom(
        recipe=name,
        params={},  # filled in by the @recipe wrapper
        cells=cells,
        ecs=ecs,
        voxel_size_nm=vox,
        offset_nm=_offset(seed, vox),
        truth=dict(truth),
    )


# --------------------------------------------------------------------------------------------
# Recipe parameters: defaults, parsing of catalog source strings


def _jsonable(value: Any) -> Any:
    if isinstance(value, (tuple, list, np.ndarray)):
        return [float(v) for v in value]
    return value


def _floats(value: Any, n: int | None, name: str) -> list[float]:
    if isinstance(value, str):
        value = [float(p) for p in value.replace("x", ",").split(",") if p.strip()]
    if np.isscalar(value):
        value = [float(value)]
    out = [float(v) for v in value]
    if n is not None and len(out) != n:
        raise PhantomError(f"{name} needs {n} numbers, got {value!r}")
    return out


#: Parameters a source string may give as one number or as three, z, y, x: '8,4,4' or '8x4x4'
#: (anisotropic voxels, a box that is not a cube; '8x4x4' needs no quoting in a catalog's CSV).
_PER_AXIS = ("voxel_nm", "size_nm")


def _coerce(recipe_name: str, key: str, text: str, default: Any) -> Any:
    """Convert a source-string value to the type of the recipe parameter's default."""
    try:
        if isinstance(default, bool):
            if text.lower() in ("1", "true", "yes"):
                return True
            if text.lower() in ("0", "false", "no"):
                return False
            raise ValueError(text)
        if key in _PER_AXIS and ("," in text or "x" in text):
            return tuple(_floats(text, 3, key))  # one value per axis, z, y, x
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float):
            return float(text)
        if isinstance(default, (tuple, list)):
            return tuple(_floats(text, len(default), key))
        return text
    except (ValueError, PhantomError) as exc:
        raise PhantomError(
            f"phantom recipe {recipe_name!r}: parameter {key!r} has a bad value {text!r} ({exc})"
        ) from None


#: Writer options a source string may carry besides the recipe's own parameters.
WRITER_OPTIONS = {"zarr_format": 2, "ngff": "0.4"}


def parse_source(source: str) -> tuple[str, dict[str, Any], dict[str, Any]]:
    """Split ``phantom:<recipe>?k=v&...`` into (recipe, recipe params, writer options).

    Writer options are ``zarr_format`` (2 or 3) and ``ngff`` ('0.4' or '0.5').
    Raises :class:`PhantomError` naming the recipe and key for anything unknown or malformed.
    """
    if not source.startswith("phantom:"):
        raise PhantomError(f"not a phantom source: {source!r} (expected 'phantom:<recipe>?...')")
    body = source[len("phantom:"):]
    name, _, query = body.partition("?")
    if name not in RECIPES:
        raise PhantomError(f"unknown phantom recipe {name!r} (known: {', '.join(sorted(RECIPES))})")
    sig = inspect.signature(RECIPES[name]).parameters
    params: dict[str, Any] = {}
    options = dict(WRITER_OPTIONS)
    for key, text in parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query)):
        if key in WRITER_OPTIONS:
            if key == "zarr_format" and not text.strip().lstrip("+-").isdigit():
                raise PhantomError(f"phantom recipe {name!r}: zarr_format must be 2 or 3, "
                                   f"got {text!r}")
            options[key] = int(text) if key == "zarr_format" else text
        elif key in sig:
            params[key] = _coerce(name, key, text, sig[key].default)
        else:
            raise PhantomError(
                f"phantom recipe {name!r} has no parameter {key!r} "
                f"(known: {', '.join(list(sig) + list(WRITER_OPTIONS))})"
            )
    _check_writer_options(options)
    for key, value in params.items():
        _check_value(name, key, value)
    check_params(name, params)
    return name, params, options


def check_params(name: str, params: Mapping[str, Any]) -> tuple[int, int, int]:
    """Check recipe ``name``'s parameters as the recipe itself would, without building it, and
    return its crop's shape: the recipe runs as a dry run up to :func:`_shape_for`, so that a
    rule tying two values together (a microvillus no shorter than its radius) or a crop too
    large to hold is refused when the catalog is read, not when the crop is reached in a build.
    Raises :class:`PhantomError` naming the recipe."""
    token = _DRY_RUN.set(True)
    try:
        RECIPES[name](**params)
    except _ShapeKnown as known:
        return known.shape
    except (ArithmeticError, ValueError, TypeError) as exc:
        # A combination no rule names (a division by a value of zero): still one error that
        # names the recipe and its values, not a traceback.
        values = ", ".join(f"{k}={v!r}" for k, v in params.items()) or "its defaults"
        raise PhantomError(f"phantom recipe {name!r} cannot make a crop from {values} "
                           f"({type(exc).__name__}: {exc})") from None
    finally:
        _DRY_RUN.reset(token)
    raise AssertionError(f"phantom recipe {name!r} built its crop without asking its shape")


#: Recipe parameters that are sizes (strictly positive) or counts (at least one), by name.
_POSITIVE_PREFIXES = ("voxel", "radius", "size", "width", "length", "thickness", "spacing",
                      "wavelength", "height", "depth", "major", "minor", "base", "lumen")


def _check_value(recipe: str, key: str, value: Any) -> None:
    """A size that is not positive or a count below one is refused when the catalog is read,
    not when the crop is generated in the middle of a build."""
    if isinstance(value, tuple):
        for v in value:
            _check_value(recipe, key, v)
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return
    if key.startswith(_POSITIVE_PREFIXES) and not value > 0:
        raise PhantomError(f"phantom recipe {recipe!r}: {key} must be positive, got {value!r}")
    if key.startswith("n_") and value < 1:
        raise PhantomError(f"phantom recipe {recipe!r}: {key} must be at least 1, got {value!r}")


def make(name: str, **params: Any) -> Phantom:
    """Build phantom ``name`` with ``params`` (unknown names or parameters raise PhantomError)."""
    if name not in RECIPES:
        raise PhantomError(f"unknown phantom recipe {name!r} (known: {', '.join(sorted(RECIPES))})")
    sig = inspect.signature(RECIPES[name]).parameters
    unknown = sorted(set(params) - set(sig))
    if unknown:
        raise PhantomError(f"phantom recipe {name!r} has no parameter(s) {', '.join(unknown)}")
    return RECIPES[name](**params)


def _check_writer_options(options: Mapping[str, Any]) -> None:
    if options.get("zarr_format") not in (2, 3):
        raise PhantomError(f"zarr_format must be 2 or 3, got {options.get('zarr_format')!r}")
    if options.get("ngff") not in ("0.4", "0.5"):
        raise PhantomError(f"ngff must be '0.4' or '0.5', got {options.get('ngff')!r}")
    if options.get("ngff") == "0.5" and options.get("zarr_format") != 3:
        raise PhantomError("OME-NGFF 0.5 is defined on zarr v3 only (use zarr_format=3)")
