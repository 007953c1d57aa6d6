# The paper's robot (Table 1) with its real devices: two direct-drive wheel motors on CANopen CiA 402
# drives (SocketCAN can0, 1 Mbit/s), a Hagisonic StarGazer and a WitMotion WT901 IMU on USB serial
# ports, and the safety sensor board (ultrasonic ring, obstacle detector, touch) on the same CAN bus.
# Install as /etc/wmr/robot.yaml (docs/deploy.md); check with `wmr check-config /etc/wmr/robot.yaml`.
robot_id: wmr-1

robot:
  mass_kg: 76.0
  inertia_kgm2: 4.8
  wheel_inertia_kgm2: 0.00072
  wheel_radius_m: 0.06
  half_track_m: 0.20
  centroid_offset_m: 0.18

loop:
  rate_hz: 500
  startup_timeout_s: 10.0
  realtime:
    sched_fifo_priority: 80      # <= LimitRTPRIO=90 of the unit
    cpu_affinity: [1]            # keep CPU 1 for the loop (see docs/deploy.md: isolcpus)
    mlockall: true               # LimitMEMLOCK=infinity in the unit
    gc_freeze: true

# The paper's experiment (Section 6): a line at 45 deg from the start, 0.2 m/s along each axis.
trajectory: {kind: line, vx_mps: 0.2, vy_mps: 0.2}

controller:
  kind: eso-asmc
  asmc: {switching: tanh, boundary_layer: 0.05}
  observer: {kind: linear, bandwidth_radps: 20.0}

estimator: {}

drivers:
  drives:
    backend: cia402
    settings:
      interface: socketcan
      channel: can0
      bitrate: 1000000
      right_node_id: 1
      left_node_id: 2
      counts_per_rev: 16384
      gear_ratio: 1.0            # direct drive
      right_sign: 1
      left_sign: -1              # the left motor is mounted mirrored
      consumer_heartbeat_ms: 100 # the drives stop by themselves 100 ms after the runtime goes silent
  position:
    backend: stargazer
    settings:
      port: /dev/wmr-stargazer   # udev symlink, systemd/99-wmr.rules
      latency_s: 0.05
      sensor_x_m: 0.0            # mounted above the axle midpoint P
      sensor_y_m: 0.0
  imu:
    backend: witmotion
    settings:
      port: /dev/wmr-imu
      configure_rate_hz: 200
      save_config: true
  ranges:   {backend: sensorboard, settings: {interface: socketcan, channel: can0}}
  obstacle: {backend: sensorboard, settings: {interface: socketcan, channel: can0}}
  touch:    {backend: sensorboard, settings: {interface: socketcan, channel: can0}}

safety:
  torque_limit_nm: 20.0
  wheel_speed_limit_radps: 30.0

telemetry:           # docs/security.md: making the CA and the certificates
  enabled: true
  mode: peer
  listen: ["tls/0.0.0.0:7447"]   # pin to the operator network's interface address on the robot
  multicast_scouting: false
  rate_hz: 50
  link_loss_stop: false          # the e-stop never depends on the network
  required: true                 # no zenoh node (port taken, bad certificate): no start (exit 1)
  tls:
    enabled: true
    ca_file: tls/ca.crt          # relative to this file: /etc/wmr/tls/ (`wmr certs DIR` makes them)
    cert_file: tls/robot.crt
    key_file: tls/robot.key
    require_client_auth: true
  access_control:
    enabled: true
    operators: ["operator-alice"]
    viewers: ["dashboard"]

systemd:
  watchdog: true
  status_interval_s: 1.0
