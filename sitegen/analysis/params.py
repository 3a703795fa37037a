"""Parameters of the per-crop membrane-topology pipeline ("Metric 8").

Every default the study fixes equals its published value (SPEC section 1). Two are this
project's own choices, since the study gives no value for them: the box's padding
(``bbox_pad_vox``, enough background for the Gaussian's reach) and the robust estimator's ball
(``robust_rings``, an estimator the study does not have). Each field can be set in the
``[analysis]`` table of ``sitegen.toml``; :mod:`sitegen.config` validates it against this schema.
"""

from __future__ import annotations

import math

from dataclasses import dataclass, field, fields
from typing import Any, Literal

#: The most random-walk steps the protrusion smoothing may ask for (the study's values ask about
#: 12, with h the mesh's mean edge length of about 17 nm; 14 with h the 16 nm working voxel).
MAX_PROTRUSION_STEPS = 10_000
#: The largest calibration sphere, in working voxels (:attr:`Params.calibration_radius_nm`).
MAX_CALIBRATION_RADIUS_VOX = 256


def _doc(text: str, **kw: Any) -> Any:
    """A dataclass field whose docstring lives in its metadata (shown in errors and docs)."""
    return field(metadata={"doc": text}, **kw)


@dataclass(frozen=True)
class Params:
    """Parameters of the mesh-based membrane topology pipeline. Lengths in nm unless named ``_vox``."""

    working_voxel_nm: float = _doc(
        "Edge of the isotropic working grid every crop is analysed on (nm). Finer crops are "
        "box-downsampled to it; coarser crops are analysed at their own size and flagged.",
        default=16.0,
    )
    downsample_threshold: float = _doc(
        "A working voxel is inside a binary mask when the block mean of the native mask reaches "
        "this value.",
        default=0.5,
    )
    surface_sigma_vox: float = _doc(
        "Sigma of the 3D Gaussian that smooths the chosen cell's binary mask before marching "
        "cubes, in working voxels (1.5 x 16 nm = 24 nm).",
        default=1.5,
    )
    surface_level: float = _doc("Iso-level of marching cubes on the smoothed mask.", default=0.5)
    bbox_pad_vox: int = _doc(
        "Padding (working voxels) around the chosen cell's bounding box before smoothing, so the "
        "Gaussian and marching cubes see background around the cell.",
        default=4,
    )
    calibration_radius_nm: float = _doc(
        "Radius of the synthetic convex sphere that fixes the sign of the curvature "
        "(it must come out positive).",
        default=400.0,
    )
    protrusion_sigma_nm: float = _doc(
        "sigma_d: the smoothing scale of the protrusion channel and the width of the band at the "
        "volume faces that is dropped from the curvature and protrusion channels (nm).",
        default=60.0,
    )
    protrusion_lambda: float = _doc(
        "Step of the random-walk Laplacian smoothing v <- v - lambda D^-1 L v.", default=0.5
    )
    protrusion_iterations: Literal["published", "calibrated"] = _doc(
        "How many smoothing iterations: 'published' uses N = round(sigma_d^2 / (2 h^2 lambda)) "
        "(h the mean edge length), which smooths at an effective scale well below sigma_d; "
        "'calibrated' uses the count whose measured attenuation matches a Gaussian of sigma_d.",
        default="published",
    )
    ecs_facing_radius_vox: int = _doc(
        "A vertex is ECS-facing when an ECS voxel lies within this many working voxels of it "
        "(max-norm).",
        default=1,
    )
    ecs_dilate_rings: int = _doc(
        "Ring-neighbour steps by which the ECS-facing vertex set is dilated on the mesh edge "
        "graph, closing single-vertex dropouts.",
        default=2,
    )
    patch_face_vertex_frac: float = _doc(
        "A face belongs to the patch when at least this fraction of its vertices is ECS-facing.",
        default=0.5,
    )
    cap_trim_vox: float = _doc(
        "Patch faces within this many working voxels of any volume face are dropped "
        "(marching-cubes cap artefacts).",
        default=2.0,
    )
    robust_rings: int = _doc(
        "Radius of the robust curvature estimator's ball, in median mesh edge lengths (about "
        "as many mesh rings): 4 = about 64 nm at 16 nm.",
        default=4,
    )

    @classmethod
    def field_docs(cls) -> dict[str, str]:
        """Each parameter's name and meaning, in declaration order."""
        return {f.name: f.metadata.get("doc", "") for f in fields(cls)}

    def __post_init__(self) -> None:
        positive = (
            "working_voxel_nm",
            "surface_sigma_vox",
            "calibration_radius_nm",
            "protrusion_sigma_nm",
            "protrusion_lambda",
        )
        for name in positive:
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        for name in ("downsample_threshold", "patch_face_vertex_frac"):
            value = getattr(self, name)
            if not 0 < value <= 1:
                raise ValueError(f"{name} must lie in (0, 1], got {value!r}")
        # The blurred mask takes values in [0, 1]: an iso-level of 0 or 1 has no surface.
        if not 0 < self.surface_level < 1:
            raise ValueError(f"surface_level must lie in (0, 1), got {self.surface_level!r}")
        # The random-walk step v - lambda (v - mean of neighbours) overshoots beyond 1 and
        # diverges beyond 2; 1 moves each vertex onto its neighbours' mean.
        if not self.protrusion_lambda <= 1:
            raise ValueError(f"protrusion_lambda must lie in (0, 1], got {self.protrusion_lambda!r}")
        # The calibration sphere must be meshable on the working grid, with room for the blur.
        least = 4 * self.working_voxel_nm
        if not self.calibration_radius_nm >= least:
            raise ValueError(f"calibration_radius_nm must be at least 4 working voxels "
                             f"({least:g} nm at working_voxel_nm = {self.working_voxel_nm:g}), "
                             f"got {self.calibration_radius_nm!r}: lower working_voxel_nm or "
                             "raise calibration_radius_nm")
        for name in ("bbox_pad_vox", "ecs_facing_radius_vox", "ecs_dilate_rings", "robust_rings",
                     "cap_trim_vox"):
            value = getattr(self, name)
            if not (value >= 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        # The random walk runs N = sigma^2 / (2 h^2 lambda) steps, h the mesh's mean edge length,
        # unknown before meshing: the working voxel stands in for it (14 at the study's values,
        # whose meshes take about 12):
        # a count in the millions, from a sigma in micrometres or a tiny lambda, would run for
        # hours on one crop without a word.
        try:
            steps = self.protrusion_sigma_nm ** 2 / (2 * self.working_voxel_nm ** 2
                                                     * self.protrusion_lambda)
        except (OverflowError, ZeroDivisionError):   # 1e200 squared; a voxel of 1e-200 nm
            steps = math.inf
        if steps > MAX_PROTRUSION_STEPS:
            raise ValueError(
                f"protrusion_sigma_nm = {self.protrusion_sigma_nm:g} with protrusion_lambda = "
                f"{self.protrusion_lambda:g} at working_voxel_nm = {self.working_voxel_nm:g} "
                f"asks for sigma^2 / (2 h^2 lambda) = {steps:.3g} smoothing steps, more than "
                f"the {MAX_PROTRUSION_STEPS} sitegen runs (h taken as the working voxel here; the "
                f"study's values ask for 14 so, and about 12 with the meshes' mean edge length)")
        # And the calibration sphere small enough to rasterise: any sphere well resolved on the
        # grid gives the sign (the study's is 25 voxels), and one of 100 um asked for a phantom
        # of 10^12 voxels, which failed every crop with a phantom's error that named no setting.
        most = MAX_CALIBRATION_RADIUS_VOX * self.working_voxel_nm
        if not self.calibration_radius_nm <= most:
            raise ValueError(f"calibration_radius_nm must be at most {MAX_CALIBRATION_RADIUS_VOX} "
                             f"working voxels ({most:g} nm at working_voxel_nm = "
                             f"{self.working_voxel_nm:g}), got {self.calibration_radius_nm!r}: "
                             "the sign is calibrated on a sphere of that radius, and any sphere "
                             "well resolved on the grid gives it (the study's: 400 nm)")
        if self.protrusion_iterations not in ("published", "calibrated"):
            raise ValueError(
                "protrusion_iterations must be 'published' or 'calibrated', "
                f"got {self.protrusion_iterations!r}"
            )
