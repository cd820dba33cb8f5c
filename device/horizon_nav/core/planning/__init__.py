"""Where to point (issue 12): the predicted fix covariance from the horizon's geometry
(`information`) and the heading advisor (`advise`). Pure: the device imports these; maps,
reports and the Monte Carlo validation live in `horizon_nav.planner`."""

from horizon_nav.core.planning.advise import HeadingAdvice, advise_heading
from horizon_nav.core.planning.information import (
    ErrorModel,
    FixPrediction,
    SiteGeometry,
    predict_fix,
    predict_view,
    site_geometry,
    terrain_slope,
)

__all__ = [
    "ErrorModel",
    "FixPrediction",
    "HeadingAdvice",
    "SiteGeometry",
    "advise_heading",
    "predict_fix",
    "predict_view",
    "site_geometry",
    "terrain_slope",
]
