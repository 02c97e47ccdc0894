# Three robots with UWB radios and three fixed UWB beacons on the walls (docs/sensors.md).  The
# beacons (agents 0-2) are anchors at surveyed positions: ranges alone fix neither translation,
# rotation nor reflection, so a range network needs three non-collinear ones.  The robots (agents
# 3-5) range to every beacon and to each other (sigma = 0.1 m).  With input: sensors the agents take
# the ranges from the robots' UWB drivers; `positions` of the robots is used only by a simulated
# world (output: sensors) and by tests.
dmsmd_scenario: 1
name: uwb_team
agents: 6
dimension: 2
edges:
- [0, 3]
- [0, 4]
- [0, 5]
- [1, 3]
- [1, 4]
- [1, 5]
- [2, 3]
- [2, 4]
- [2, 5]
- [3, 4]
- [3, 5]
- [4, 5]
positions:
- [0.0, 0.0]
- [10.0, 0.0]
- [0.0, 10.0]
- [3.0, 2.0]
- [6.0, 5.0]
- [2.0, 7.0]
anchors: [0, 1, 2]
measurement: {model: range, sigma: 0.1}
# the robots start from the middle of the room
prior: {information: 0.01, anchor_information: 1000000.0, mean: [4.0, 4.0]}
# recommended for ranges (README, "Nonlinear measurements"): each likelihood counts 3 times, ramped in
# over 20 steps
step_size: {kind: ramp, a: 1.0, t0: 20.0}
estimation: {likelihood_scale: 3}
gvi: {rule: spherical_radial, hessian: gauss_newton, iterations: 3}
weights: metropolis
