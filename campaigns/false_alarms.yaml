# The designed false-alarm rate (issue 24): fault-free full ascents in both sensor-noise
# grades, 3,000 per grade. The alerts are designed for at most 1e-3 false alarms per flight
# (alerts.FALSE_ALARM_PER_FLIGHT); no alarm in 3,000 flights bounds the rate below 1e-3 at
# 95 % (0 in n: below 3 / n). campaign.json gives the alarms per flight and per update with
# their intervals, and the tail of the healthy estimates |f_hat| / sigma against N(0, 1)
# (docs/campaigns.md); `report` draws their QQ figure.
name: false_alarms
seed: 24
flights: 6000
scenario: ../scenarios/nominal.yaml
noise: {grade: [navigation, tactical], scale: 1.0}
groups:
  - name: fault_free
