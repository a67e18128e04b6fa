"""The closed loop shared by every backend and controller: perceive → command → send."""
