"""Manager-style MDP terms: small pure functions over a batched State, selected by name in config."""
