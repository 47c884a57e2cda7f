"""The simulator: actuation and odometry noise (`noise`), one step of the agent with its
collision rule (`dynamics`), whole noisy random walks, jitted and vmapped (`walk`), and the
paper's simplified grid world with its exact hitting times (`gridworld`)."""
