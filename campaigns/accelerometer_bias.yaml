# The accelerometer bias of campaigns/anomalies.yaml at ten times its sizes (issue 22):
# 0 to 2 milli-g at navigation grade, 0 to 20 at tactical, onsets 30..170 s, the first
# 200 s of the ascent. No modelled fault is seeded: every named-fault alarm is a
# misdiagnosis. The figures under "anomalies" of campaign.json (docs/estimator.md).
name: accelerometer_bias_sizes
seed: 2024
flights: 120
scenario: ../scenarios/nominal.yaml
duration: 200.0
groups:
  - name: accelerometer_bias/navigation
    noise: {grade: navigation}
    anomalies:
      accelerometer_bias: {value: [0.0, 2.0], onset: [30.0, 170.0]}
  - name: accelerometer_bias/tactical
    noise: {grade: tactical}
    anomalies:
      accelerometer_bias: {value: [0.0, 20.0], onset: [30.0, 170.0]}
