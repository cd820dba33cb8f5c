"""Where to point (issue 12): region maps of the predicted fix quality per heading
(`maps`), their figures over a hillshade (`report`), the prediction's validation against the
batch Monte Carlo (`validate`) and its BENCHMARKS.md section (`bench_plan`). The pure math the
device needs is in `horizon_nav.core.planning` (re-exported here)."""

from horizon_nav.core.planning import ErrorModel, HeadingAdvice, advise_heading

__all__ = ["ErrorModel", "HeadingAdvice", "advise_heading"]
