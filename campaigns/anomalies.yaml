# Faults outside the estimator's model (issue 22): each anomaly alone, over a range of
# sizes and onsets, in both sensor-noise grades. Sizes are drawn uniformly from 0 to a few
# times the smallest size detected in 95 % of flights within 20 s of onset (per grade,
# docs/estimator.md), so that the detection probability is seen rising with size; the
# centre-of-pressure shift is felt through the dynamic pressure, its onsets are in the
# atmosphere. No modelled fault is seeded: every named-fault alarm is a misdiagnosis.
# The first 200 s of the ascent (onsets to 170 s); campaign.json gives the figures under "anomalies" (docs/campaigns.md).
name: anomalies
seed: 2022
flights: 360
scenario: ../scenarios/nominal.yaml
duration: 200.0
groups:
  - name: thrust_misalignment/navigation
    noise: {grade: navigation}
    anomalies:
      thrust_misalignment: {value: [0.0, 0.006], onset: [30.0, 170.0]}
  - name: thrust_misalignment/tactical
    noise: {grade: tactical}
    anomalies:
      thrust_misalignment: {value: [0.0, 0.02], onset: [30.0, 170.0]}
  - name: accelerometer_bias/navigation
    noise: {grade: navigation}
    anomalies:
      accelerometer_bias: {value: [0.0, 0.2], onset: [30.0, 170.0]}
  - name: accelerometer_bias/tactical
    noise: {grade: tactical}
    anomalies:
      accelerometer_bias: {value: [0.0, 2.0], onset: [30.0, 170.0]}
  - name: center_of_pressure_shift/navigation
    noise: {grade: navigation}
    anomalies:
      center_of_pressure_shift: {value: [0.0, 0.3], onset: [30.0, 100.0]}
  - name: center_of_pressure_shift/tactical
    noise: {grade: tactical}
    anomalies:
      center_of_pressure_shift: {value: [0.0, 5.0], onset: [30.0, 100.0]}
