# EXAMPLE (made on in-memory fake devices, i2snake.calibration.fakes) — i2snake calibration file (written by `i2snake calibrate`; SI units: rad, m, N, N·m).
# q_true = q_measured - homing offset; teleop commands u = (x_d - offset)/gain
#   + (backlash/2)·tanh(xdot_d/smoothing_velocity) per tendon DOF.
calibration:
  version: 1
  date: '2026-12-13T09:00:00+00:00'
  devices:
    snake: snake-example
    force_sensor: FT12288
    master: trakstar-example
  tendons:
    date: '2026-12-13T09:00:00+00:00'
    smoothing_velocity: 0.02
    dofs:
    - name: roll
      backlash_rad: 0.039880451614283774
      backlash_std_rad: 0.00014389973933056887
      gain: 0.9699174937904005
      gain_std: 0.00019439946210685942
      offset_rad: -9.439535990252553e-05
      rms_residual_rad: 0.0009549986212535383
    - name: proximal_A
      backlash_rad: 0.06022705664404889
      backlash_std_rad: 0.0001676173336688673
      gain: 0.9198797011228835
      gain_std: 0.00024276757866200713
      offset_rad: -0.00010763773600093587
      rms_residual_rad: 0.0009824318160390488
    - name: proximal_B
      backlash_rad: 0.050025651101059
      backlash_std_rad: 0.00016389157986506937
      gain: 0.949675345507827
      gain_std: 0.0002448461232668273
      offset_rad: -2.4158576933860977e-05
      rms_residual_rad: 0.0009980991152853844
    - name: middle_A
      backlash_rad: 0.08011352678941289
      backlash_std_rad: 0.000168345850719879
      gain: 0.9002560727059262
      gain_std: 0.0002394310050685795
      offset_rad: 6.634200501134533e-05
      rms_residual_rad: 0.0009689293703138112
    - name: middle_B
      backlash_rad: 0.029740707231040747
      backlash_std_rad: 0.0001811892471449685
      gain: 0.9299369445928793
      gain_std: 0.00026428213274422015
      offset_rad: 4.35113653855413e-05
      rms_residual_rad: 0.001079969924432469
    - name: distal_A
      backlash_rad: 0.07007720632933064
      backlash_std_rad: 0.00017908885876130265
      gain: 0.9598485276314767
      gain_std: 0.00027113954324308164
      offset_rad: -1.933935117424138e-05
      rms_residual_rad: 0.00109724747981763
    - name: distal_B
      backlash_rad: 0.04985761780303472
      backlash_std_rad: 0.00015756160916124333
      gain: 0.9396564477720795
      gain_std: 0.00023290304120019602
      offset_rad: 0.00010487407454587968
      rms_residual_rad: 0.0009494139268681072
  ft:
    date: '2026-12-13T09:00:00+00:00'
    bias:
    - 0.80294900816225
    - -0.2971138354050381
    - 2.0996523665891953
    - 0.019857689795059193
    - -0.009971776652671675
    - 0.005047293938707708
    bias_std:
    - 0.0021940955963994464
    - 0.00215699317566617
    - 0.00343396021551366
    - 9.062174425549458e-05
    - 8.837731351510407e-05
    - 6.738678659662354e-05
    noise_std:
    - 0.04906146902682105
    - 0.048231833677927015
    - 0.07678568473918372
    - 0.0020263638039488695
    - 0.001976176806885836
    - 0.0015068143561532193
    cal_file: ''
    gain_error:
    - 6.88876291274898e-05
    - -0.0002900600264781339
    - 0.00024901946049538104
    - -8.451997392755484e-05
    - -0.00024984858623100514
    - 0.0004343718782433559
    max_crosstalk: 0.0017058790625844745
  master:
    date: '2026-12-13T09:00:00+00:00'
    T_monitor_tracker:
    - - 3.103460953019018e-05
      - -0.9999998139600416
      - 0.0006091935117047678
      - 0.10014970981338818
    - - 0.9999999976256357
      - 3.1072085611502205e-05
      - 6.150816306659055e-05
      - -0.19993186000277022
    - - -6.152708053650036e-05
      - 0.0006091916013765382
      - 0.9999998125499878
      - 0.29998304700229805
    - - 0.0
      - 0.0
      - 0.0
      - 1.0
    rms_m: 0.0010032161826150534
    max_m: 0.002743134589557938
    rms_rad: 0.00041397079404261665
    max_rad: 0.0004981355329045248
    scale: 0.3
    scale_limits:
    - 0.05
    - 1.0
  homing:
    date: '2026-12-13T09:00:00+00:00'
    method: hard_stop
    offsets:
      roll: 0.0
      proximal_A: 0.0
      proximal_B: 0.0
      middle_A: 0.0
      middle_B: 0.0
      distal_A: 0.0
      distal_B: 0.0
