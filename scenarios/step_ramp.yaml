# Evolving faults: a drag step and a gimbal ramp during the first stage.
name: step_ramp
faults:
  thrust_loss: 1.0
  drag_increase: {value: 3.0, onset: 60.0}
  gimbal_sluggishness: {value: 25.0, onset: 40.0, ramp: 20.0}
  pitch_sensor_gain: 0.5
