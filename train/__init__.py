"""Two-phase flax LSTMs (reach / manipulation) trained on demonstrations: a later issue fills this in."""
