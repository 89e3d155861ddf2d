name: acrobot
id: Acrobot-v1
solved: -100
