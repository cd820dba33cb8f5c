"""Where to point: the predicted fix covariance from the horizon's geometry (`information`),
the heading advisor (`advise`) and the heading that tells an ambiguous fix's hypotheses apart
(`discriminate`). Pure: the device imports these; maps,
reports and the Monte Carlo validation live in `horizon_nav.planner`."""

from horizon_nav.core.dem.height_error import terrain_slope
from horizon_nav.core.planning.advise import HeadingAdvice, advise_heading
from horizon_nav.core.planning.information import (
    ErrorModel,
    FixPrediction,
    SiteGeometry,
    predict_fix,
    predict_view,
    site_geometry,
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
