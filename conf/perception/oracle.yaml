# The twin's exact part map (proves control before learned perception).
name: oracle
min_car_pixels: 60   # at 640 px width; fewer → target lost
