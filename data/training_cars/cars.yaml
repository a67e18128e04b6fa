# sim.target.mesh list of the procedural training cars (python -m nser.sim.cars);
# paths relative to the working directory, front +x, up +z
- {mesh: data/training_cars/car_00.glb, length_m: 0.2901}  # sedan
- {mesh: data/training_cars/car_01.glb, length_m: 0.2636}  # hatchback
- {mesh: data/training_cars/car_02.glb, length_m: 0.3982}  # estate
- {mesh: data/training_cars/car_03.glb, length_m: 0.3502}  # suv
- {mesh: data/training_cars/car_04.glb, length_m: 0.4106}  # pickup
- {mesh: data/training_cars/car_05.glb, length_m: 0.3723}  # sports
- {mesh: data/training_cars/car_06.glb, length_m: 0.3065}  # van
- {mesh: data/training_cars/car_07.glb, length_m: 0.3824}  # sedan
- {mesh: data/training_cars/car_08.glb, length_m: 0.2538}  # hatchback
- {mesh: data/training_cars/car_09.glb, length_m: 0.3966}  # estate
- {mesh: data/training_cars/car_10.glb, length_m: 0.3092}  # suv
- {mesh: data/training_cars/car_11.glb, length_m: 0.419}  # pickup
- {mesh: data/training_cars/car_12.glb, length_m: 0.2824}  # sports
- {mesh: data/training_cars/car_13.glb, length_m: 0.3514}  # van
- {mesh: data/training_cars/car_14.glb, length_m: 0.3208}  # sedan
- {mesh: data/training_cars/car_15.glb, length_m: 0.2418}  # hatchback
