"""The two processes' command lines and wiring: ``dscquad sitl`` and ``dscquad autopilot``."""
