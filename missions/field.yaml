# A field-like variant of missions/paper.yaml: the same 300 x 300 m survey flown at 30 m with
# 4 dB of log-normal shadowing (typical of open terrain at 2.4 GHz; field values run 2 to 8 dB),
# the maximum-likelihood estimator as the primary and the active search on. benchmarks/goals.py
# scores the estimators and the search at this noise level and at the paper's.
# Copy this file and edit it for your own mission; every key is documented in docs/mission.md.
name: field
origin:                      # WGS84 position of the ENU origin (survey's south-west corner)
  lat_deg: 35.7275
  lon_deg: -78.6960
  alt_m: 0.0
survey:
  width_m: 300               # along the tracks
  height_m: 300              # across the tracks
  track_spacing_m: 30
  waypoint_spacing_m: 30
  heading_deg: 90            # tracks run east
  start_corner: south-west
flight:
  altitude_m: 30             # above home
  speed_m_s: 10
  acceptance_radius_m: 2     # a waypoint counts as reached this close
  max_distance_from_home_m: 1000  # geofence: no waypoint farther than this from home
  max_altitude_m: 120        # refuse to plan above this
  max_waypoints: 1000        # refuse larger missions (autopilot mission storage)
radio:
  frequency_hz: 2.4e9
  bandwidth_hz: 20.0e6
  tx_power_dbm: 20
  path_loss:
    pl0_db: null             # null: free space at frequency_hz and d0_m (40.05 dB at 2.4 GHz, 1 m)
    d0_m: 1
    exponent: 2
  shadowing_sigma_db: 4      # dB; open terrain, 2.4 GHz
  noise_figure_db: 6
  driver: simulated          # or a plug-in from the companion.radio_drivers entry points
  options: {}                # driver options (simulated: sample_noise_db)
  samples_per_reading: 1     # readings averaged at each waypoint
  dwell_s: 0                 # seconds spent reading at each waypoint
  read_timeout_s: 5          # a reading slower than this (plus dwell) is given up
  simulated_target_enu_m: [150, 150, 0]
localization:
  strategy: ML               # dB-domain maximum likelihood (docs/localization.md)
  reference: DRL
  threshold_m: 20            # theta
  reliability_beta_m: 1      # beta
  target_up_m: 0             # known target altitude (ENU up)
  min_anchor_spread_m: 2     # anchor sets closer than this to a line give no fix
  degenerate: no_fix         # or min_norm: the paper-literal pseudo-inverse
  area_constraint: true      # the target is inside the survey (WLLS, ML, ML-PL0, HYBRID use it)
simulation:
  trials: 1000
  grid: 11
  targets: both
  seed: 1
search:                      # what to fly once the estimate is good (docs/search.md)
  mode: active               # re-plan to a pattern around the estimate
  trigger_error_m: 45        # re-plan once the 95 % error radius is below this
  leg_points: 41             # waypoints per leg of the pattern (two legs)
  uncertainty_sigmas: 4      # half-leg in standard deviations of the estimate
  min_half_leg_m: null       # floor of a half-leg; null = flight altitude above the target
  max_half_leg_m: 150        # ceiling of a half-leg
  fallback_factor: 1         # back to the lawnmower if the estimate moves this x the leg away
