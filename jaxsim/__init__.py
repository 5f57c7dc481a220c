"""jaxsim: a pure-functional JAX simulator of floating-base robots (see README.md)."""
