# ppc-ftc-monitor: a learned sensor monitor (a GRU) in front of ppc-ftc, fitted by regression on the true
# state the env reports (read by experiments/train_monitor.py; docs/CONTROLLER.md 11)
algo: ppc-ftc-monitor
suites: [sensor, compound, standard]   # a round flies `aircraft` aircraft of each, one episode each
aircraft: 256
rounds: 1                   # round 0 flown by ppc-ftc on the true state; a DAgger round (the monitor in
truth_fraction: [1.0]       # the loop for half the aircraft) lost most of the gain in a prototype (CONTROLLER.md 11)
iterations: [600]           # Adam steps per round, each on batch_size whole 20 s episodes
batch_size: 32
learning_rate: 2.0e-3       # cosine-annealed to 0 over each round
loss_weights: [0.1, 1.0, 4.0, 1.0]   # V, alpha, theta, q (theta most: the envelope is on theta)
label_half_width: 5         # labels smoothed over +-5 steps: the white noise leaves them, the faults stay
hidden_size: 64
head_size: 64
