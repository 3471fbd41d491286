"""Visual features and their interaction matrices.

Every interaction matrix ``L`` gives the feature velocity ``ds/dt = L u`` under the camera twist
``u = (v, w)`` (linear first, current camera frame), for a static scene: ``dP/dt = -v - w x P``.

Modules: :mod:`~vsenvs.features.point` (image points, polar points), :mod:`~vsenvs.features.line` (straight
lines), :mod:`~vsenvs.features.segment`, :mod:`~vsenvs.features.moments` (dense and discrete image moments),
:mod:`~vsenvs.features.ellipse`, :mod:`~vsenvs.features.sphere`, :mod:`~vsenvs.features.cylinder`,
:mod:`~vsenvs.features.pose` (theta-u and translations), :mod:`~vsenvs.features.hybrid` (the 2 1/2 D features:
an image point, its log-depth and theta-u), :mod:`~vsenvs.features.luminance` (the grey level of every
pixel, photometric visual servoing) and :mod:`~vsenvs.features.jacobian`.
"""

from vsenvs.features.cylinder import (
    cylinder_feature,
    cylinder_interaction,
    cylinder_limb_lines,
    cylinder_limb_plane,
    cylinder_lines_interaction,
)
from vsenvs.features.ellipse import (
    ProjectedEllipse,
    ellipse_area,
    ellipse_features,
    ellipse_from_conic,
    ellipse_interaction,
    project_circle,
)
from vsenvs.features.hybrid import (
    HYBRID_SCHEMES,
    ctc_features,
    ctc_interaction,
    hybrid_features,
    hybrid_interaction,
    log_depth_interaction,
)
from vsenvs.features.jacobian import eye_to_hand_jacobian, feature_jacobian
from vsenvs.features.line import (
    FeatureLines,
    ImageLine,
    line_interaction,
    project_line,
    project_line_through,
    wrap_angle,
)
from vsenvs.features.luminance import (
    LuminanceFeature,
    image_gradient,
    luminance_interaction,
    normalized_interaction,
)
from vsenvs.features.moments import (
    area,
    area_interaction,
    centered_moment_interaction,
    centered_moments,
    centroid,
    centroid_interaction,
    discrete_moments,
    inverse_depth_plane,
    moment_interaction,
    moments_order,
    orientation,
    orientation_interaction,
    polygon_moments,
)
from vsenvs.features.point import (
    FeaturePoints,
    pixel_point_interaction,
    point_features,
    point_interaction,
    polar_point,
    polar_point_interaction,
)
from vsenvs.features.pose import cdtc_interaction, cto_interaction, thetau_interaction
from vsenvs.features.segment import segment_features, segment_interaction
from vsenvs.features.sphere import (
    project_sphere,
    sphere_feature,
    sphere_feature_from_ellipse,
    sphere_interaction,
    sphere_plane,
)

__all__ = [
    "HYBRID_SCHEMES",
    "FeatureLines",
    "FeaturePoints",
    "ImageLine",
    "LuminanceFeature",
    "ProjectedEllipse",
    "area",
    "area_interaction",
    "cdtc_interaction",
    "centered_moment_interaction",
    "centered_moments",
    "centroid",
    "centroid_interaction",
    "cto_interaction",
    "ctc_features",
    "ctc_interaction",
    "cylinder_feature",
    "cylinder_interaction",
    "cylinder_limb_lines",
    "cylinder_limb_plane",
    "cylinder_lines_interaction",
    "discrete_moments",
    "ellipse_area",
    "ellipse_features",
    "ellipse_from_conic",
    "ellipse_interaction",
    "eye_to_hand_jacobian",
    "feature_jacobian",
    "hybrid_features",
    "hybrid_interaction",
    "image_gradient",
    "inverse_depth_plane",
    "line_interaction",
    "log_depth_interaction",
    "luminance_interaction",
    "moment_interaction",
    "moments_order",
    "normalized_interaction",
    "orientation",
    "orientation_interaction",
    "pixel_point_interaction",
    "point_features",
    "point_interaction",
    "polar_point",
    "polar_point_interaction",
    "polygon_moments",
    "project_circle",
    "project_line",
    "project_line_through",
    "project_sphere",
    "segment_features",
    "segment_interaction",
    "sphere_feature",
    "sphere_feature_from_ellipse",
    "sphere_interaction",
    "sphere_plane",
    "thetau_interaction",
    "wrap_angle",
]
