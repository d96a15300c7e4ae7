"""The paper's analyses: regret maths, the regret of a finished run, evaluating a run on fresh
episodes, and the Cartpole study with an iLQR supervisor."""
