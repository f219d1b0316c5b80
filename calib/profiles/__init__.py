"""Profiles: what a camera needs to be undistorted, and the files that carry it.

- :mod:`calib.profiles.profile`: :class:`Profile` and :class:`ParameterCovariance`, our JSON;
- :mod:`calib.profiles.formats`: OpenCV's and ROS's YAML, reading and writing by format or path;
- :mod:`calib.profiles.approximate`: the closest OpenCV model to a lens OpenCV cannot hold.
"""

from calib.profiles.formats import (
    PROFILE_FORMATS,
    detect_format,
    from_opencv_yaml,
    from_ros_yaml,
    import_profile,
    load_profile,
    output_format,
    read_profile,
    save_profile,
    to_opencv_yaml,
    to_ros_yaml,
    write_profile,
)
from calib.profiles.profile import PROFILE_FORMAT, CoveredField, ParameterCovariance, Profile

__all__ = [
    "PROFILE_FORMAT",
    "PROFILE_FORMATS",
    "CoveredField",
    "ParameterCovariance",
    "Profile",
    "detect_format",
    "from_opencv_yaml",
    "from_ros_yaml",
    "import_profile",
    "load_profile",
    "output_format",
    "read_profile",
    "save_profile",
    "to_opencv_yaml",
    "to_ros_yaml",
    "write_profile",
]
