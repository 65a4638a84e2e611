"""lrxr: Vision-and-Language Navigation with fine-grained landmark supervision, in JAX/Flax."""

__version__ = "0.1.0"
