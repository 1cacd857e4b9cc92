# A thrust loss at 60 s that the propellant cannot make up (Fig. 7, docs/prognosis.md):
# the engine runs dry at 383.5 s short of the orbit; navigation-grade sensors.
name: thrust_loss_noisy
faults:
  thrust_loss: {value: 9.0, onset: 60.0}
  drag_increase: 4.0
noise: {seed: 1, grade: navigation}
