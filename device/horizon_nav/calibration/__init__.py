"""Camera calibration (issue 9): chessboard / ChArUco targets (`boards`), OpenCV's
``calibrateCamera`` with per-view reprojection errors, writing the `core.camera` file the
device loads (`calibrate`), and synthetic target images rendered through a known camera model
for tests and the self-test (`render`)."""
