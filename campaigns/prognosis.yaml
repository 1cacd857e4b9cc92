# The prognosis campaign: thrust losses from 0 to 12 % with onsets through the flight (to
# 300 s), alone and with the other three faults alongside, and fault-free flights, in both
# sensor-noise grades. About half the flights with a loss run out of propellant short of
# the orbit (from lift-off a loss above ~6.9 % does; from 200 s a 7.5 % loss still makes
# it). campaign.json's "prognosis" holds the figures of docs/prognosis.md per grade.
name: prognosis
seed: 2323
flights: 400
scenario: ../scenarios/nominal.yaml
noise: {grade: [navigation, tactical], scale: 1.0}
groups:
  - name: fault_free
    weight: 1
  - name: thrust_loss
    weight: 2
    faults:
      thrust_loss: {value: [0.0, 12.0], onset: [0.0, 300.0]}
  - name: thrust_loss_and_others
    weight: 2
    faults:
      thrust_loss: {value: [0.0, 12.0], onset: [0.0, 300.0]}
      drag_increase: {value: [0.0, 8.0], onset: [0.0, 60.0]}
      gimbal_sluggishness: {value: [0.0, 50.0], onset: [0.0, 200.0]}
      pitch_sensor_gain: {value: [0.0, 1.0], onset: [0.0, 200.0]}
