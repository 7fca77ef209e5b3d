"""Neuroevolution of decision networks: the paper's GA (paper_ga), fitness, the loop, I/O."""
