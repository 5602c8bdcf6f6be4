"""Motion profiles: named presets of the estimator's parameters for one kind of motion.

Each is a ROS 2 params file, config/profiles/NAME.yaml (usable as it is with --params-file),
whose estimator section holds motion_profile: NAME and the values that differ from the
defaults. A user's own values override the preset (`with_profile`).
"""
from __future__ import annotations

import os
import sys
from typing import Optional

PROFILES = ('rail', 'foot', 'oscillating', 'free')
_SOURCE_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__)))), 'config', 'profiles')


def profile_path(name: str) -> str:
    """The preset file of profile `name`: in the source tree, else in the ament share dir, else
    where pip put setup.py's data files (<prefix>/share/imu_position)."""
    from imu_position.parameters import ParameterError
    if name not in PROFILES:
        raise ParameterError(f'unknown motion_profile {name!r}; one of: {", ".join(PROFILES)}')
    here = os.path.join(_SOURCE_DIR, name + '.yaml')
    if os.path.isfile(here):
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        shared = os.path.join(get_package_share_directory('imu_position'), 'config', 'profiles',
                              name + '.yaml')
        if os.path.isfile(shared):
            return shared
    except Exception:  # noqa: BLE001 - no ament index (pip install)
        pass
    installed = os.path.join(sys.prefix, 'share', 'imu_position', 'config', 'profiles',
                             name + '.yaml')
    if os.path.isfile(installed):
        return installed
    raise ParameterError(f'the preset of motion_profile {name!r} is missing ({here})')


def profile_values(name: Optional[str]) -> dict:
    """The preset's parameter values ({} for no profile)."""
    if not name:
        return {}
    from imu_position.parameters import load_ros_parameters_yaml
    values = load_ros_parameters_yaml(profile_path(name), 'estimator')
    values.pop('motion_profile', None)
    return values


def with_profile(params: Optional[dict]) -> dict:
    """params over the preset of params['motion_profile'] (if any)."""
    params = dict(params or {})
    return {**profile_values(params.get('motion_profile')), **params}
