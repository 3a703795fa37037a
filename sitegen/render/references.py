"""Fixed texts of the Methods page that are definitions, not results: SPEC's reading guide of H
and its numbered reference list."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["GuideEntry", "READING_GUIDE", "REFERENCES", "WHOLE_CELL_RADIUS_NM"]

@dataclass(frozen=True)
class GuideEntry:
    """One line of the H reading guide (SPEC 1.5): a curvature and what it looks like.

    ``name`` is the letters-only stem of the paper's macros (``\\HGuideFlat``).
    """

    name: str
    h_per_nm: float
    meaning: str

    @property
    def radius_nm(self) -> float:
        """R = 1 / |H|, nm: the radius of a sphere with this mean curvature."""
        return 1.0 / self.h_per_nm

    @property
    def cylinder_radius_nm(self) -> float:
        """1 / (2 |H|), nm: the radius of a cylinder (a microvillus shaft, a tubule) with this mean
        curvature, half the sphere's, since a cylinder is curved in one direction only. SPEC's
        guide quotes R = 1/|H| throughout, so its "microvillus shaft (50 nm)" at 0.020 /nm is a
        shaft of 25 nm radius; a 50 nm shaft reads 0.010 /nm. Both radii are shown."""
        return 0.5 / self.h_per_nm


#: SPEC section 1, step 5: the reading guide of |H| values (1/nm), definitions rather than
#: results. Defined once, here; the site and the paper both read it.
READING_GUIDE: tuple[GuideEntry, ...] = (
    GuideEntry("Flat", 0.001, "flat"),
    GuideEntry("GentleBend", 0.005, "gentle bend"),
    GuideEntry("CellBody", 0.010, "cell body"),
    GuideEntry("MicrovillusShaft", 0.020, "microvillus shaft"),
    GuideEntry("MicrovillusTip", 0.050, "sharp microvillus tip"),
    GuideEntry("Spike", 0.100, "very sharp spike"),
)

#: The radius (nm) of the whole cell body that the guide's caveat on "cell body" compares with:
#: a cell is microns across, so its body is far flatter than the guide's line of that name.
WHOLE_CELL_RADIUS_NM = 5000.0

#: The Methods page's references, numbered in the order the page first cites them (a test
#: keeps it so): SPEC's list and the statistics' sources, each (authors, title, venue and year,
#: DOI or None, URL when there is no DOI; neither for a conference talk with neither).
REFERENCES: tuple[tuple[str, str, str, str | None, str | None], ...] = (
    ("Lorensen & Cline", "Marching cubes: a high resolution 3D surface construction algorithm",
     "SIGGRAPH 1987", "10.1145/37401.37422", None),
    ("van der Walt et al.", "scikit-image: image processing in Python", "PeerJ 2014",
     "10.7717/peerj.453", None),
    ("Pinkall & Polthier", "Computing discrete minimal surfaces and their conjugates",
     "Experimental Mathematics 1993", "10.1080/10586458.1993.10504266", None),
    ("Meyer, Desbrun, Schr\u00f6der & Barr",
     "Discrete differential-geometry operators for triangulated 2-manifolds",
     "Visualization and Mathematics III, 2003", "10.1007/978-3-662-05105-4_2", None),
    ("Desbrun, Meyer, Schr\u00f6der & Barr",
     "Implicit fairing of irregular meshes using diffusion and curvature flow", "SIGGRAPH 1999",
     "10.1145/311535.311576", None),
    ("Felzenszwalb & Huttenlocher", "Distance transforms of sampled functions",
     "Theory of Computing 2012", "10.4086/toc.2012.v008a019", None),
    ("Silversmith", "edt: multi-label anisotropic Euclidean distance transform 3D", "software",
     "10.5281/zenodo.10815870", None),
    ("Hyndman & Fan", "Sample quantiles in statistical packages", "The American Statistician 1996",
     "10.1080/00031305.1996.10473566", None),
    ("Cliff", "Dominance statistics: ordinal analyses to answer ordinal questions",
     "Psychological Bulletin 1993", "10.1037/0033-2909.114.3.494", None),
    ("Newcombe", "Confidence intervals for an effect size measure based on the Mann-Whitney "
     "statistic. Part 2: asymptotic methods and evaluation", "Statistics in Medicine 2006",
     "10.1002/sim.2324", None),
    ("Hanley & McNeil", "The meaning and use of the area under a receiver operating "
     "characteristic (ROC) curve", "Radiology 1982", "10.1148/radiology.143.1.7063747", None),
    ("The Khronos Group", "glTF 2.0 specification", "specification, 2021", None,
     "https://registry.khronos.org/glTF/specs/2.0/glTF-2.0.html"),
    ("Dawson-Haggerty et al.", "trimesh", "software", None, "https://github.com/mikedh/trimesh"),
    ("Google", "model-viewer", "software", None, "https://github.com/google/model-viewer"),
    ("Maitin-Shepard et al.", "Neuroglancer", "software", None,
     "https://github.com/google/neuroglancer"),
    ("Heinrich et al.", "Whole-cell organelle segmentation in volume electron microscopy",
     "Nature 2021", "10.1038/s41586-021-03977-3", None),
    ("Xu et al.", "An open-access volume electron microscopy atlas of whole cells and tissues",
     "Nature 2021", "10.1038/s41586-021-03992-4", None),
    ("Harris et al.", "Array programming with NumPy", "Nature 2020",
     "10.1038/s41586-020-2649-2", None),
    ("Maurer, Qi & Raghavan",
     "A linear time algorithm for computing exact Euclidean distance transforms of binary "
     "images in arbitrary dimensions",
     "IEEE TPAMI 2003", "10.1109/TPAMI.2003.1177156", None),
    ("Virtanen et al.", "SciPy 1.0: fundamental algorithms for scientific computing in Python",
     "Nature Methods 2020", "10.1038/s41592-019-0686-2", None),
    ("Benjamini & Hochberg", "Controlling the false discovery rate: a practical and powerful "
     "approach to multiple testing", "Journal of the Royal Statistical Society B 1995",
     "10.1111/j.2517-6161.1995.tb02031.x", None),
    ("Romano, Kromrey, Coraggio & Skowronek", "Appropriate statistics for ordinal level data: "
     "should we really be using t-test and Cohen's d for evaluating group differences on the "
     "NSSE and other surveys?", "Annual meeting of the Florida Association of Institutional "
     "Research, 2006", None, None),
)


