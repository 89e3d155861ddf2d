name: lunarlander
id: LunarLander-v3
solved: 200
