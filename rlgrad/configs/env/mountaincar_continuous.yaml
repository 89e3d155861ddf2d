# MountainCarContinuous-v0: a Box(1) force; +100 at the flag minus 0.1 x force^2 a step (solved: 90,
# its gymnasium threshold). Its reward is sparse: an exploring policy (gSDE) finds the flag.
id: MountainCarContinuous-v0
name: mountaincar_continuous   # the option's name (the id's own would be mountaincarcontinuous)
