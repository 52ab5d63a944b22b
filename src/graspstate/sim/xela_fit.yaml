# Fitted by `graspstate fit-sensor` (graspstate.sim.sensor_fit) from real raw-tactile CSVs;
# regenerate with the same command rather than editing by hand.
source:
  root: ../shared/data/gsa-tactile-raw-3obj
  cases: 18
  objects:
  - appbox
  - bingho
  - cokele
clock:
  tactile_hz: 65.9243
  step_ms_mean: 15.1689
  step_ms_std: 0.5819
  step_ms_min: 11.0
  step_ms_max: 18.0
  rows_min: 91
  rows_max: 101
  duration_s_mean: 1.4368
encoding:
  normal_axis: x
  floor_counts: 0
  full_scale_counts: 255
  block_variance_share_ycbcr:
  - 0.4939
  - 0.1339
  - 0.1072
sensor:
  noise_counts:
  - 2.557
  - 2.1494
  - 2.8964
  dead_channel_share:
  - 0.0
  - 0.1215
  - 0.1528
  response_half_force_n:
  - 1.8762
  - 9.7947
  - 4.4816
  response_full_counts:
  - 306.8668
  - 210.5445
  - 152.444
  object_gain_log_sd: 0.2827
  taxel_gain_log_sd: 0.695
  ratio_y_log_sd: 0.9343
  ratio_z_log_sd: 0.8088
  object_ratio_y_log_sd: 0.2307
  object_ratio_z_log_sd: 0.1934
  lift_y_rise_counts: 11.3514
  relax_per_s: 0.0211
object_response_counts:
  x:
    appbox: 230.0071
    bingho: 404.7159
    cokele: 310.4262
  y:
    appbox: 159.0282
    bingho: 219.6382
    cokele: 267.2082
  z:
    appbox: 91.4268
    bingho: 222.1858
    cokele: 174.3978
labels:
  sliding:
    mean:
    - 0.2251
    - 0.0746
    - 0.0799
    x_early: 0.2556
    x_late: 0.2179
    zero_channels: 5.1667
    zero_share: 0.2693
    saturated_share: 0.0087
    x_taxel_std: 0.2098
    step_noise_counts:
    - 2.9659
    - 2.3446
    - 1.9383
    cases: 6
  appropriate:
    mean:
    - 0.6203
    - 0.1799
    - 0.2181
    x_early: 0.6345
    x_late: 0.6158
    zero_channels: 6.3333
    zero_share: 0.1794
    saturated_share: 0.0493
    x_taxel_std: 0.2699
    step_noise_counts:
    - 2.4956
    - 3.4226
    - 2.2624
    cases: 6
  excessive:
    mean:
    - 0.8003
    - 0.3662
    - 0.4144
    x_early: 0.8065
    x_late: 0.7985
    zero_channels: 4.8333
    zero_share: 0.108
    saturated_share: 0.1558
    x_taxel_std: 0.1822
    step_noise_counts:
    - 1.6858
    - 2.7942
    - 2.2041
    cases: 6
