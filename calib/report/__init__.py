"""The calibration report: the pictures an engineer looks at before trusting a calibration.

:func:`make_report` draws, for a calibration profile and whatever else is at
hand (the full result with every fitted model, the correspondences, one
calibration image, the true camera of a simulation):

1. ``radial``: f(r) of every fitted model over [0, the image corner's
   radius], the knots r1.. and r2, the data reach and the valid radius marked
   (the seed's Fig. 2), and how far each model's radial displacement is from
   the reference (the truth, or the profile's model), in pixels; for a wide-angle
   (angular) profile ``angular`` instead: h(theta) = r_d / theta over [0, the
   farthest corner's angle], its knots, theta2, the data's largest angle and the
   valid angle marked (the residuals of 3b are then drawn against theta too);
2. ``lines``: a grid of straight lines distorted by the reference lens and
   undistorted by each fit, the error magnified (the seed's Fig. 3);
3. ``residual_vectors``: the residual vectors of every view over the image,
   magnified; ``residual_stats``: per-view RMS, the residual cloud and the
   residuals against the radius; ``residual_structure``: border against inner
   corners, outer against inner radius, the mean residual per board row and
   column (what the gate's structure reasons measure);
4. ``coverage``: where in the image the calibration has corners and where the
   model extrapolates;
5. the model-selection table and the parameter standard deviations (HTML
   tables, not pictures);
6. ``image``: one calibration image before and after undistortion, the board
   rows drawn through the corners;
7. ``uncertainty``: the projection uncertainty over the image (from the
   profile's covariance) with the corners' coverage;
8. ``diff``: the pixel difference to a previous calibration (after the best
   rotation) over the image;
9. ``plane-NAME``: per measuring plane given, its metric view: the extent its target
   covered in mm on a top view, the 1 sigma (mm) of a measured point over it, the pose
   and the mm per pixel at the image centre (:mod:`~calib.report.plane_figure`).

A figure that needs data the caller did not give is left out, and the report
says what it would need. :meth:`Report.html` is one self-contained HTML page
(PNG images inline as ``data:`` URIs).

The package: :mod:`~calib.report.document` the report as data,
:mod:`~calib.report.context` its checked inputs, :mod:`~calib.report.figures`
the pictures (figure 1 in :mod:`~calib.report.lens_figure`) (matplotlib, imported only when drawing), :mod:`~calib.report.text`
summary, warnings and tables, :mod:`~calib.report.html` the page (a Jinja2
template with autoescaping, ``templates/report.html``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from numpy.typing import NDArray

from calib.calibration.results import CalibrationResult, ModelComparison
from calib.planes import Plane
from calib.profiles.profile import Profile
from calib.report import text
from calib.report.context import make_context
from calib.report.document import Cell, Figure, Report, Row, Table
from calib.report.figures import draw_figures
from calib.report.lens_figure import radial_function
from calib.simulate import VirtualCamera
from calib.targets.views import View

__all__ = ["Cell", "Figure", "Report", "Row", "Table", "make_report", "radial_function"]


def make_report(
    profile: Profile,
    *,
    result: CalibrationResult | ModelComparison | None = None,
    views: Sequence[View] | None = None,
    image: NDArray[Any] | None = None,
    image_name: str = "",
    truth: VirtualCamera | Profile | None = None,
    previous: Profile | None = None,
    planes: Mapping[str, Plane] | None = None,
    planes_note: str = "",
    title: str = "Calibration report",
) -> Report:
    """Draw the report of a calibration.

    Args:
        profile: the calibration the report is about (e.g. a camera's active
            version). Alone it gives f(r), the straight-lines picture and the
            per-view RMS it records.
        result: the full result it came from (``undistort calibrate --json``;
            a :class:`ModelComparison` adds every fitted model and the
            selection table); its fit named in ``profile.quality["fit"]`` is the
            profile's, the others are drawn beside it.
        views: the correspondences the result was fitted on, in its order:
            they place the residuals in the image and give the coverage.
        image: one calibration image ``(H, W)`` or ``(H, W, 3)`` of the
            profile's size, for the before/after picture.
        image_name: its name; when it is a view's name, that view's corners are drawn.
        truth: the true camera of simulated data (a virtual camera, or a
            profile of it); f(r) and the straight lines are then compared with it.
        previous: the calibration this one replaces (e.g. the camera's previously
            active version), for the difference heatmap.
        planes: measuring planes of the camera by name (:class:`calib.planes.Plane`,
            estimated with this profile), one metric-view figure each.
        planes_note: what the planes are (e.g. which version their poses are of),
            added to each plane's caption.
        title: the page title.

    Returns:
        The :class:`Report`; ``report.html()`` is the page.

    Raises:
        InvalidInputError: an image of another size than the profile's, or views
            that do not belong to the result (other point counts or names), or a
            plane of another image size.

    Example:
        >>> from calib.camera import Intrinsics
        >>> from calib.models import make_model
        >>> lens = make_model("r2r4", {"k1": -0.2, "k2": 0.05})
        >>> report = make_report(Profile(Intrinsics(500, 0, 500, 319.5, 239.5), lens, (640, 480)))
        >>> [f.key for f in report.figures]
        ['radial', 'lines']
    """
    ctx = make_context(
        profile, result, views, image, image_name, truth, previous, planes, planes_note
    )
    figures = draw_figures(ctx)
    return Report(
        title=title,
        summary=tuple(text.summary(ctx)),
        figures=tuple(figures),
        tables=tuple(text.tables(ctx)),
        warnings=tuple(text.warnings(ctx)),
        missing=tuple(ctx.missing),
        verdict=text.verdict(ctx),
    )
