# i2snake calibration file (written by `i2snake calibrate`; SI units: rad, m, N, N·m).
# q_true = q_measured - homing offset; teleop commands u = (x_d - offset)/gain
#   + (backlash/2)·tanh(xdot_d/smoothing_velocity) per tendon DOF.
calibration:
  version: 1
  date: '2026-12-13T09:35:22+00:00'
  devices:
    snake: sim snake motors
  tendons:
    date: '2026-12-13T09:35:22+00:00'
    smoothing_velocity: 0.02
    dofs:
    - name: roll
      backlash_rad: 0.025047584410207914
      backlash_std_rad: 0.00013655895828798532
      gain: 0.9987402158640138
      gain_std: 0.000189693245941976
      offset_rad: 3.151623323577378e-05
      rms_residual_rad: 0.0009346910267520468
    - name: proximal_A
      backlash_rad: 0.040381606048448745
      backlash_std_rad: 7.702039259214981e-05
      gain: 0.9946759827419505
      gain_std: 0.00012038803688688672
      offset_rad: 0.00352774226133362
      rms_residual_rad: 0.0004908499498037062
    - name: proximal_B
      backlash_rad: 0.04137410907284342
      backlash_std_rad: 4.9197799002378945e-05
      gain: 0.9958540030493681
      gain_std: 7.699827864295448e-05
      offset_rad: -0.0004247749290701307
      rms_residual_rad: 0.00031393984140115736
    - name: middle_A
      backlash_rad: 0.04135164114882684
      backlash_std_rad: 8.621025093917926e-05
      gain: 0.9952984680967839
      gain_std: 0.00013484999549005086
      offset_rad: 0.002585500191580629
      rms_residual_rad: 0.0005498147094093136
    - name: middle_B
      backlash_rad: 0.04198635292245375
      backlash_std_rad: 8.613857244742885e-05
      gain: 0.9966785934276304
      gain_std: 0.0001349332253946675
      offset_rad: -5.839411181314472e-05
      rms_residual_rad: 0.0005501540570352049
    - name: distal_A
      backlash_rad: 0.042164191224208114
      backlash_std_rad: 0.00014768873806393753
      gain: 0.9973323040334923
      gain_std: 0.00023150531697620186
      offset_rad: -0.004222055312581958
      rms_residual_rad: 0.0009439008738370524
    - name: distal_B
      backlash_rad: 0.0419665691106179
      backlash_std_rad: 0.0001729178339983131
      gain: 0.9985134961522196
      gain_std: 0.00027136821582335774
      offset_rad: -0.0022833264547358757
      rms_residual_rad: 0.0011064311584411705
