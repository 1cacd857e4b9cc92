# The anomaly alarm's false alarms (issue 22): fault-free flights in both grades, with the
# sensor noise as the central node is told (scale 1) and 1.5 and 2 times larger than it is
# told (run with --estimator noise_scale=1.0: a wrong noise level is not an anomaly).
name: anomaly_null
seed: 2023
flights: 90
scenario: ../scenarios/nominal.yaml
groups:
  - name: told
    noise: {grade: [navigation, tactical], scale: 1.0}
  - name: noise_x1.5
    noise: {grade: [navigation, tactical], scale: 1.5}
  - name: noise_x2
    noise: {grade: [navigation, tactical], scale: 2.0}
