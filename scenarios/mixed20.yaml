# Mixed: the uwb20 layout with ranges (sigma = 0.1 m) on every edge, except that the four anchor
# stations measure bearings (sigma = 0.02 rad) to the tags they see.
dmsmd_scenario: 1
name: mixed20
agents: 20
dimension: 2
edges:
- [0, 6]
- [0, 7]
- [1, 9]
- [1, 13]
- [1, 15]
- [1, 18]
- [1, 19]
- [2, 4]
- [2, 11]
- [2, 16]
- [3, 8]
- [3, 10]
- [3, 17]
- [4, 10]
- [4, 11]
- [4, 16]
- [5, 6]
- [5, 7]
- [5, 9]
- [5, 12]
- [5, 13]
- [5, 14]
- [5, 15]
- [5, 18]
- [5, 19]
- [6, 7]
- [6, 12]
- [7, 9]
- [7, 12]
- [7, 13]
- [7, 14]
- [7, 15]
- [7, 18]
- [7, 19]
- [8, 10]
- [8, 17]
- [9, 12]
- [9, 13]
- [9, 14]
- [9, 15]
- [9, 18]
- [9, 19]
- [10, 11]
- [10, 12]
- [10, 16]
- [10, 17]
- [11, 16]
- [12, 14]
- [12, 16]
- [12, 17]
- [13, 14]
- [13, 15]
- [13, 18]
- [13, 19]
- [14, 15]
- [14, 18]
- [14, 19]
- [15, 18]
- [15, 19]
- [16, 17]
- [18, 19]
positions:
- [0.0, 0.0]
- [20.0, 0.0]
- [20.0, 20.0]
- [0.0, 20.0]
- [15.49, 15.543]
- [10.276, 6.144]
- [1.971, 7.901]
- [8.353, 1.815]
- [1.878, 18.985]
- [12.743, 5.221]
- [8.829, 18.535]
- [17.158, 16.196]
- [8.063, 9.874]
- [13.18, 2.094]
- [11.001, 5.886]
- [16.834, 2.156]
- [13.225, 16.662]
- [5.092, 17.118]
- [16.7, 1.333]
- [13.735, 1.022]
anchors: [0, 1, 2, 3]
measurement:
  model: range
  sigma: 0.1
  edges:
    0->6: {model: bearing, sigma: 0.02}
    0->7: {model: bearing, sigma: 0.02}
    1->9: {model: bearing, sigma: 0.02}
    1->13: {model: bearing, sigma: 0.02}
    1->15: {model: bearing, sigma: 0.02}
    1->18: {model: bearing, sigma: 0.02}
    1->19: {model: bearing, sigma: 0.02}
    2->4: {model: bearing, sigma: 0.02}
    2->11: {model: bearing, sigma: 0.02}
    2->16: {model: bearing, sigma: 0.02}
    3->8: {model: bearing, sigma: 0.02}
    3->10: {model: bearing, sigma: 0.02}
    3->17: {model: bearing, sigma: 0.02}
prior: {information: 0.01, anchor_information: 1000000.0, mean: centroid}
# recommended for ranges and bearings (docs/nonlinear.md): each likelihood counts 3 times,
# ramped in over 100 steps
step_size: {kind: ramp, a: 1.0, t0: 100.0}
estimation: {likelihood_scale: 3}
gvi: {rule: spherical_radial, hessian: gauss_newton, iterations: 3}
weights: metropolis
