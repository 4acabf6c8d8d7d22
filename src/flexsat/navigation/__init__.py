"""Navigation: sensor models (truth side) and estimators (flight-software side).

* :mod:`flexsat.navigation.sensors`: star tracker, rate gyro, wheel tachometers and piezo strain
  sensors, sampled from the truth state with noise streams from the run's seed
  (:func:`~flexsat.navigation.sensors.sensor_rng`).
* :mod:`flexsat.navigation.mekf`: multiplicative extended Kalman filter (attitude, gyro bias).
* :mod:`flexsat.navigation.modal_observer`: Kalman filter on the nominal modal model.
* :mod:`flexsat.navigation.metrics`: APE, RPE, knowledge error, NEES and NIS with chi-square bounds.

The estimators are built from nominal parameters only (the scenario's ``spacecraft``, ``piezo``,
``sensors`` and ``navigation`` sections), never from the truth plant.
"""
