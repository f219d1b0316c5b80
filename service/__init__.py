"""service: the HTTP layer, storage, calibration jobs and the ``undistort`` command."""
