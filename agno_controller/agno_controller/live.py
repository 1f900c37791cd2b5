"""Live reconfiguration: rebuild a core object with new gains/config while keeping its running state.

The core classes have no "replace config, keep state" method yet; these helpers copy the state
attributes (documented below) from the old object to a freshly constructed one. No math happens here.
If the core grows ``AdmittanceFilter.with_config`` / ``FlightController.with_gains``, use those instead.
"""

from __future__ import annotations

import numpy as np
from agno_msgs_free_pkg.admittance import AdmittanceConfig, AdmittanceFilter
from agno_msgs_free_pkg.control import AttitudeGains, FlightController, PositionGains


def rebuilt_admittance(old: AdmittanceFilter, config: AdmittanceConfig) -> AdmittanceFilter:
    """A filter with ``config`` continuing ``old``'s reference: same start pose (workspace centre),
    reference position/velocity/acceleration and last update time."""
    new = AdmittanceFilter(config)
    new._start = list(old._start)
    new._pos, new._vel, new._acc = list(old._pos), list(old._vel), list(old._acc)
    new._t = old._t
    return new


def rebuilt_controller(old: FlightController, position: PositionGains, attitude: AttitudeGains) -> FlightController:
    """A controller with the new gains continuing ``old``'s state: the adapted disturbance d^ (re-clipped
    to the new d_max on the next update), the tilt command-filter state and the last update time."""
    new = FlightController(old.params, position, attitude)
    new.disturbance = np.array(old.disturbance, dtype=float)
    new._tilt = None if old._tilt is None else list(old._tilt)
    new._t = old._t
    return new
