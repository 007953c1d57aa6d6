# From rest at the origin: A 2 m square (square-2m.csv) with random skid and slip under the robot's 20 N m torque limit; the path
# ends at the start point at 20 s and the robot must park on it.
name: skid-square-csv-from-rest
description: "CSV square 2 m at 0.4 m/s; random slip (seed 3, |u| <= 0.1 m/s, |theta| <= 1.5 rad/s, 1 Hz); 20 N m; parks at the end"
duration_s: 25.0
dt_s: 0.002
trajectory: {kind: csv, file: square-2m.csv}
slip: {kind: random, seed: 3, u_max: 0.1, theta_max: 1.5, bandwidth_hz: 1.0}
initial: {x_m: 0.0, y_m: 0.0, phi_rad: 0.0, v_mps: 0.0, w_radps: 0.0}
plant: {torque_limit_nm: 20.0}
