# The paper's SRL/DRL comparison across shadowing sigma and UAV altitude (11 x 11 grid).
#   companion sweep missions/sweeps/srl_drl_sigma_altitude.yaml --out out/sweep
# 4 x 3 = 12 points; each is one `companion simulate` run with its own derived seed.
base: ../paper.yaml
strategies: all
references: [SRL, DRL]
seed: 1
overrides:
  simulation.trials: 200
  simulation.targets: grid
axes:
  radio.shadowing_sigma_db: [0.1, 0.5, 1, 2]
  flight.altitude_m: [10, 20, 40]
