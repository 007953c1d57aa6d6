# configs/sim-emulated.yaml on the kernel's CAN stack: the emulated CiA 402 drives and sensor board,
# and the real drivers talking to them, open SocketCAN sockets on vcan0 instead of an in-process
# virtual bus (the StarGazer and IMU stay on pseudo-terminals). Needs a Linux kernel with the vcan
# module and the interface up:
#   sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0
#   wmr run --config configs/sim-vcan.yaml --record run.mcap      wmr replay run.mcap
# (`make test-socketcan` runs it in a small VM where the host kernel has no CAN: docs/drivers.md.)
# docs/configuration.md documents every key.
robot_id: sim

robot: {}            # nominal model for the controller: Table 1 defaults

loop:
  rate_hz: 500
  dt_clamp_factor: 3.0
  overrun_warn_interval_s: 1.0
  status_interval_s: 0.2
  startup_timeout_s: 3.0
  autostart: true      # simulation: start moving once ready (the robot waits for `wmr cmd ROBOT start`)
  realtime:
    sched_fifo_priority: 0     # no SCHED_FIFO on a laptop; the robot's config sets it
    cpu_affinity: []
    mlockall: false
    gc_freeze: true
    gc_collect_interval_s: 0.02

trajectory: {kind: circle, radius_m: 1.0, omega_radps: -1.0}

controller:
  kind: eso-asmc
  kinematic: {k1: 1.0, k2: 1.5, k3: 2.2}
  asmc: {lambda_v: 0.5, lambda_w: 0.5, mu_v: 1.5, mu_w: 1.5, eta: 0.5, mu_max: 5.0,
         switching: tanh, boundary_layer: 0.05}
  observer: {kind: linear, bandwidth_radps: 20.0}

estimator: {}        # defaults: docs/estimation.md

drivers:
  drives:   {backend: fake, settings: {counts_per_rev: 16384, rate_noise_radps: 0.0}}
  position: {backend: fake, seed: 1, settings: {rate_hz: 10.0, latency_s: 0.05, noise_xy_m: 0.01, noise_yaw_rad: 0.01}}
  imu:      {backend: fake, seed: 2, settings: {rate_hz: 200.0, gyro_noise_radps: 0.002, gyro_bias_radps: 0.01,
                                             accel_noise_mps2: 0.02, accel_bias_mps2: 0.01}}
  ranges:   {backend: fake, seed: 3}
  obstacle: {backend: fake, seed: 4}
  touch:    {backend: fake}

sim:                 # the simulated robot the fakes are fed from
  devices: emulated  # fake: drivers read the plant; emulated: the real drivers talk to device emulators
  can_interface: socketcan   # the emulated CAN devices and their drivers on SocketCAN ...
  can_channel: vcan0         # ... on this interface
  slip: {kind: paper}
  plant: {rolling_resistance: 0.015}   # a hard floor: coasting stops, a disabled robot comes to rest
  initial: {x_m: 0.0, y_m: 0.0, phi_rad: 0.0}

safety:              # docs/safety.md: every threshold, and what the supervisor cannot protect against
  torque_limit_nm: 20.0
  wheel_speed_limit_radps: 30.0
  decel_mps2: 1.0
  slow_distance_m: 1.0
  stop_distance_m: 0.35

telemetry:           # zenoh: `wmr telemetry` on this machine finds it with no flags (docs/telemetry.md)
  enabled: true
  mode: peer
  listen: ["tcp/127.0.0.1:7447"]
  multicast_scouting: false
  rate_hz: 50
  required: false    # port taken (a robot on this machine): a warning, the simulation runs on without it

systemd:
  watchdog: true
  status_interval_s: 1.0
  max_overrun_streak: 50
