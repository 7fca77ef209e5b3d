"""cdmjax: collective decision-making in swarms, simulated and evolved in JAX."""

__version__ = "0.1.0"
