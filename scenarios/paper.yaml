# The paper's case study (Fig. 3, 5, 6): four faults seeded from lift-off, noise-free.
name: paper
faults:
  thrust_loss: 1.0
  drag_increase: 4.0
  gimbal_sluggishness: 25.0
  pitch_sensor_gain: 0.5
