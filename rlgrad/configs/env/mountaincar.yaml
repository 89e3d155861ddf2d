# MountainCar-v0: -1 a step until the car reaches the flag (solved: -110, its gymnasium threshold).
id: MountainCar-v0
