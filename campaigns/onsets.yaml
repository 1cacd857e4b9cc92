# Faults that appear mid-flight (issue 21): one fault per flight, a step (or a ramp, in the
# ramp groups) with its onset drawn through the part of the ascent where that fault is
# observable (docs/estimator.md): thrust and pitch gain through both stages, drag in the
# atmosphere (up to about 170 s), the gimbal where the servo moves (the lift-off window and
# the staging transient at 153.5 s). Sizes from the WARN threshold (central_ivhm/alerts.py)
# to twice the paper's seeded fault (1, 4, 25, 0.5 %). Fault-free flights give the
# false-positive rate of the diagnoser beside them. Both grades; full ascents. The
# statistics over every update, windows across the onset included, are the onset figures
# of campaign.json (docs/campaigns.md).
name: onsets
seed: 21
flights: 448
scenario: ../scenarios/nominal.yaml
noise: {grade: [navigation, tactical], scale: 1.0}
groups:
  - name: fault_free
    weight: 2
  - name: thrust_step
    weight: 2
    faults:
      thrust_loss: {value: [0.5, 2.0], onset: [5.0, 330.0]}
  - name: drag_step
    weight: 2
    faults:
      drag_increase: {value: [2.0, 8.0], onset: [5.0, 170.0]}
  - name: gimbal_step_liftoff
    faults:
      gimbal_sluggishness: {value: [10.0, 50.0], onset: [1.0, 25.0]}
  - name: gimbal_step_staging
    faults:
      gimbal_sluggishness: {value: [10.0, 50.0], onset: [150.0, 175.0]}
  - name: pitch_step
    weight: 2
    faults:
      pitch_sensor_gain: {value: [0.25, 1.0], onset: [5.0, 330.0]}
  - name: thrust_ramp
    faults:
      thrust_loss: {value: [0.5, 2.0], onset: [5.0, 290.0], ramp: [10.0, 40.0]}
  - name: drag_ramp
    faults:
      drag_increase: {value: [2.0, 8.0], onset: [5.0, 130.0], ramp: [10.0, 40.0]}
  - name: gimbal_ramp_staging
    faults:
      gimbal_sluggishness: {value: [10.0, 50.0], onset: [140.0, 160.0], ramp: [5.0, 15.0]}
  - name: pitch_ramp
    faults:
      pitch_sensor_gain: {value: [0.25, 1.0], onset: [5.0, 290.0], ramp: [10.0, 40.0]}
