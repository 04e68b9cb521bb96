"""The bi-manual paper's MPC constants (Tables I-II: control at 10 Hz), importing nothing, so that the training
settings the command line is built from can state them as defaults without loading numpy."""

PAPER_CONSTANTS = {"P": 5.0, "Q_v": 200.0, "Q_a": 1.0, "M": 20, "N": 15, "eps": 1e-4, "dt": 0.1}
