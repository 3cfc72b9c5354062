# i²Snake real hardware: how each device is reached. SI units except device counts.
# Loaded by i2snake.config.hardware.load_hardware (unknown keys are errors).
# `i2snake hw busload` computes the CAN load of this layout; `i2snake hw emulate` starts an
# emulator of every device on loopback / python-can's virtual bus.

can_buses:
  # One bus per subsystem: the 7 snake drives alone use ~23 % of 1 Mbit/s at 100 Hz, the
  # 12 instrument drives ~40 %; all 19 on one bus would be ~62 % (see `i2snake hw busload`).
  snake: {interface: socketcan, channel: can0, bitrate: 1000000}
  instruments: {interface: socketcan, channel: can1, bitrate: 1000000}

# EPOS2 70/10-style drives on Maxon EC 13 motors.  counts_per_rad = 4 × encoder_lines ×
# gear_ratio × transmission / 2π (EPOS2 positions are quadcounts, qc).
snake:
  bus: snake
  master_id: 120            # this driver's heartbeat (0x700 + 120), consumed by every drive
  rate: 100.0               # [paper] snake motors at 100 Hz
  heartbeat_period: 0.010   # drives and driver produce a heartbeat every 10 ms
  heartbeat_timeout: 0.050  # a node silent for 50 ms is lost → all axes quick-stopped
  master_timeout: 0.200     # drives fault (EMCY 0x8130) if this driver is silent for 200 ms
  homing_method: -4         # current threshold, negative speed: run into the hard stop
  homing_current: 0.3       # A
  homing_speed: 0.2         # rad/s (joint)
  homing_offset: 0.12       # rad of joint travel from the hard stop to the zero (straight)
  axes:
    - {name: roll, node_id: 1, encoder_lines: 512, gear_ratio: 24.0, transmission: 2.0, sign: 1}  # roll pulley 8 mm / capstan 4 mm
    - {name: proximal_A, node_id: 2, encoder_lines: 512, gear_ratio: 24.0, transmission: 1.8, sign: 1}  # ≈ actuation radius 7.2 mm / capstan 4 mm
    - {name: proximal_B, node_id: 3, encoder_lines: 512, gear_ratio: 24.0, transmission: 1.8, sign: 1}
    - {name: middle_A, node_id: 4, encoder_lines: 512, gear_ratio: 24.0, transmission: 1.8, sign: 1}
    - {name: middle_B, node_id: 5, encoder_lines: 512, gear_ratio: 24.0, transmission: 1.8, sign: 1}
    - {name: distal_A, node_id: 6, encoder_lines: 512, gear_ratio: 24.0, transmission: 1.8, sign: 1}
    - {name: distal_B, node_id: 7, encoder_lines: 512, gear_ratio: 24.0, transmission: 1.8, sign: 1}

instruments:
  instrument_left:
    bus: instruments
    master_id: 121
    rate: 100.0
    heartbeat_period: 0.010
    heartbeat_timeout: 0.050
    axes:
      - {name: instrument_left_hinge_1, node_id: 1, encoder_lines: 512, gear_ratio: 16.0, transmission: 2.0}
      - {name: instrument_left_hinge_2, node_id: 2, encoder_lines: 512, gear_ratio: 16.0, transmission: 2.0}
      - {name: instrument_left_hinge_3, node_id: 3, encoder_lines: 512, gear_ratio: 16.0, transmission: 2.0}
      - {name: instrument_left_hinge_4, node_id: 4, encoder_lines: 512, gear_ratio: 16.0, transmission: 2.0}
      - {name: instrument_left_hinge_5, node_id: 5, encoder_lines: 512, gear_ratio: 16.0, transmission: 2.0}
      - {name: instrument_left_grasper, node_id: 6, encoder_lines: 512, gear_ratio: 16.0, transmission: 2.0}
  instrument_right:
    bus: instruments
    master_id: 122
    rate: 100.0
    heartbeat_period: 0.010
    heartbeat_timeout: 0.050
    axes:
      - {name: instrument_right_hinge_1, node_id: 7, encoder_lines: 512, gear_ratio: 16.0, transmission: 2.0}
      - {name: instrument_right_hinge_2, node_id: 8, encoder_lines: 512, gear_ratio: 16.0, transmission: 2.0}
      - {name: instrument_right_hinge_3, node_id: 9, encoder_lines: 512, gear_ratio: 16.0, transmission: 2.0}
      - {name: instrument_right_hinge_4, node_id: 10, encoder_lines: 512, gear_ratio: 16.0, transmission: 2.0}
      - {name: instrument_right_hinge_5, node_id: 11, encoder_lines: 512, gear_ratio: 16.0, transmission: 2.0}
      - {name: instrument_right_grasper, node_id: 12, encoder_lines: 512, gear_ratio: 16.0, transmission: 2.0}

arm:
  controller_host: 172.31.1.147   # KUKA controller, KONI port
  controller_port: null           # the port it sends from (setPortOnController); null: port's
  port: 30200                     # FRI default
  bind_host: 0.0.0.0
  version: 1                      # Sunrise.OS 1.x → FRI 1.15
  send_period: 0.001              # [paper] iiwa link at 1 kHz
  max_age: 0.020

force_sensor:
  kind: netft
  netft:
    host: 192.168.1.1
    port: 49152
    bind_host: 0.0.0.0
    counts_per_force: 1000000.0   # read cfgcpf from http://<box>/netftapi2.xml
    counts_per_torque: 1000000.0  # cfgcpt
    rated_force: [80.0, 80.0, 240.0]   # ATI Mini40 SI-80-4
    rated_torque: [4.0, 4.0, 4.0]
    max_age: 0.010
    rdt_rate: 7000.0              # comrdtrate: records/s (the Net F/T's most); the loop takes them all
    rdt_buffer: 7                 # comrdtbsiz: 7 records per datagram, 1 kHz of datagrams for the
                                  # 1 kHz loop (buffered RDT; 1: a datagram per record, real-time)
    calibration: ""               # FTxxxxx.cal (serial, rated range), relative to this file
  daq:                            # [paper] Mini40 through an NI USB-6009
    channels: Dev1/ai0:5
    terminal: RSE                 # the 6009 has 4 differential pairs only: 6 gauges need RSE
    calibration: ""               # your sensor's FTxxxxx.cal, relative to this file
    rate: 8000.0                  # [paper] 8 kHz per gauge: 6 × 8 kS/s = the 6009's 48 kS/s
                                  # aggregate (NI's figure, not checked here)
    voltage_range: 10.0
    max_age: 0.010

master:                           # PLUS Server streaming a trakSTAR
  host: 127.0.0.1
  port: 18944
  pose_device: MasterToTracker
  jaw_device: JawToTracker
  grip_closed: 0.0
  max_age: 0.050

tip_sensor:                       # EM sensor on the snake tip (i2snake calibrate tendons)
  host: 127.0.0.1                 # PLUS Server; a reference sensor on the snake base gives
  port: 18944                     # the tip pose in the snake base frame
  device: TipToSnakeBase
  max_age: 0.050

pedals:
  device: "PCsensor FootSwitch Keyboard"   # or /dev/input/eventN
  grab: true
  keys: {global: KEY_A, teleop: KEY_B, nullspace: KEY_C}
