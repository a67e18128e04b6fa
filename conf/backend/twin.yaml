# The embedded digital twin, on simulated time.
name: twin
