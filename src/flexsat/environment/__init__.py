"""Physics models of the space environment: orbit, gravity gradient, magnetic field (bottom floor).

Pure functions, compiled with numba where the plant calls them at every RK4 stage, so that the
truth plant (:mod:`flexsat.dynamics.model`), the flight software's field model
(:mod:`flexsat.control.momentum`) and the tests evaluate one implementation:

* :mod:`flexsat.environment.orbit`: two-body Keplerian orbit from minimal elements (circular is
  ``e = 0``), position and velocity in N at any time (Kepler's equation solved by a safeguarded
  Newton iteration);
* :mod:`flexsat.environment.torques`: gravity-gradient torque ``T = 3 mu / |r|^5 (r_B x J r_B)``
  and the magnetic torque ``m x B_B``;
* :mod:`flexsat.environment.field`: the centred / tilted dipole of Basilisk's
  ``magneticFieldCenteredDipole`` in a planet frame rotating uniformly about N's z axis, and IGRF
  through the optional ``ppigrf`` package (extra ``flexsat[igrf]``), tabulated on a time grid.

This floor imports only :mod:`flexsat.params` and numpy / numba: it never imports the plant, the
controllers or the loop.
"""

from flexsat.environment.field import dipole_field_N, field_table, planet_angle
from flexsat.environment.orbit import Orbit, kepler_E, orbit_from_params, orbit_rv
from flexsat.environment.torques import gravity_gradient_torque, magnetic_torque

__all__ = ["Orbit", "orbit_from_params", "orbit_rv", "kepler_E", "dipole_field_N", "planet_angle",
           "field_table", "gravity_gradient_torque", "magnetic_torque"]
