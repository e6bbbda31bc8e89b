"""The system model (paper Section II): channel, kinematics, energy, fairness, rewards, and the scenario and
clustering they act on. Nothing here imports the environment, the learner, the stages, the run files or the figures."""
