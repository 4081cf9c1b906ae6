"""hilo: a declarative problem compiler for machine-learning-supported optimal control and estimation."""

__version__ = "0.1.0"
FORMAT_VERSION = 1
