# A realistic variant of missions/field.yaml: the simulated world is what our real flights saw
# (a B205mini on a multicopter at 40 m), while the estimators keep assuming free space. Field
# figures: fitted path-loss exponent n = 4-5 (not 2), 6.5-8.4 dB of scatter correlated along the
# path over tens of metres, step drops of up to 40 dB (antenna pattern, blockage), dropouts.
# The world model and every key of radio.truth: docs/channel.md.
name: realistic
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
  altitude_m: 40             # the real flights' altitude
  speed_m_s: 10
  acceptance_radius_m: 2     # a waypoint counts as reached this close
  max_distance_from_home_m: 1000  # geofence: no waypoint farther than this from home
  max_altitude_m: 120        # refuse to plan above this
  max_waypoints: 1000        # refuse larger missions (autopilot mission storage)
radio:
  frequency_hz: 2.4e9
  bandwidth_hz: 20.0e6
  tx_power_dbm: 20
  path_loss:                 # the ASSUMED model the estimators convert with: free space
    pl0_db: null             # null: free space at frequency_hz and d0_m (40.05 dB at 2.4 GHz, 1 m)
    d0_m: 1
    exponent: 2              # free space; the real world fits 4-5 (radio.truth.exponent)
  shadowing_sigma_db: 7      # dB; the field scatter was 6.5-8.4 dB about the fitted model
  shadowing_decorrelation_m: 30  # the scatter was correlated along the path over tens of metres
  noise_figure_db: 6
  driver: simulated          # or a plug-in from the companion.radio_drivers entry points
  options: {}                # driver options (simulated: sample_noise_db)
  samples_per_reading: 1     # readings averaged at each waypoint
  dwell_s: 0                 # seconds spent reading at each waypoint
  read_timeout_s: 5          # a reading slower than this (plus dwell) is given up
  sample_rate_hz: 30         # read continuously along the path, as the real receiver did
  simulated_target_enu_m: [150, 150, 0]
  truth:                     # the simulated world where it differs from the assumed model
    exponent: 4              # the lower end of the fitted n = 4-5
    pl0_db: 8.0              # the true model meets free space at 40 m (the nearest range,
                             # overhead) and falls as d^-4 beyond; with PL0 as assumed (40 dB)
                             # and n = 4 the emitter would be below the noise floor past ~75 m
    antenna: dipole          # vertical dipole: a null overhead, floored at -40 dB (the drops)
    dropout_pct: 10          # readings lost at random, as on the real link
    sensitivity_dbm: null    # null: the receiver noise floor (-95 dBm at 20 MHz, NF 6 dB)
localization:
  strategy: ML-CH            # robust ML with PL0 and the exponent unknown (docs/localization.md)
  reference: DRL
  threshold_m: 20            # theta
  reliability_beta_m: 1      # beta
  target_up_m: 0             # known target altitude (ENU up)
  min_anchor_spread_m: 2     # anchor sets closer than this to a line give no fix
  degenerate: no_fix         # or min_norm: the paper-literal pseudo-inverse
  area_constraint: true      # the target is inside the survey (WLLS, ML, ML-PL0, HYBRID use it)
  bin_m: 10                  # continuous readings averaged over each 10 m of travel
simulation:
  trials: 1000
  grid: 11
  targets: both
  seed: 1
search:                      # what to fly once the estimate is good (docs/search.md)
  mode: lawnmower            # the whole survey: with shadowing correlated over 30 m a short
                             # pattern reads nearly the same field (docs/realistic.md); fly
                             # --search active follows an emitter found outside (docs/search.md)
  trigger_error_m: 25        # re-plan once the 95 % error radius is below this
  leg_points: 41             # waypoints per leg of the pattern (two legs)
  uncertainty_sigmas: 4      # half-leg in standard deviations of the estimate
  min_half_leg_m: null       # floor of a half-leg; null = flight altitude above the target
  max_half_leg_m: 150        # ceiling of a half-leg
  fallback_factor: 1         # back to the lawnmower if the estimate moves this x the leg away
