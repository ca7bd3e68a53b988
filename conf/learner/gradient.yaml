# Analytic policy gradient (learners/gradient.py): back-propagate the episodic
# return of eq. 8 through KinematicSim, the cascade and the kinematics.
# Roll-outs are counted as simulated episodes (a batch of M per step counts M).
name: gradient
optimizer: adam
lr: 0.01
lr_decay: 1.0           # lr <- lr * lr_decay after every update
grad_clip: 1.0          # global gradient norm
weight_decay: 0.0
objective: return       # loss = −R; or log_return (−log R)
init_std: 0.0         # >0: the output parameters start at N(0, init_std^2) per trial seed (the paper: 0)
