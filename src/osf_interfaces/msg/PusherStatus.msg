# What the world's pusher does with the commands on /pusher/cmd_vel: the state of the arm's
# driver, or of the simulator's floating pusher. Latched (transient local) on /pusher/status,
# sent again on every change of state or reason and on every refused command, so a planner
# knows when its commands go nowhere.

# Stamp of the change; frame_id empty.
std_msgs/Header header

# waiting: no joint state from the arm yet; moving: a transit move (to the ready or the sleep
# pose), commands are refused until it ends; ready: taking commands; stopped: halted (the stop
# service, a fault, lost joint states) until resumed; asleep: parked in the sleep pose.
string state

# Why the pusher is in this state, or why the last command was refused; empty: nothing to say.
string reason

# Commands refused since the node started (each refusal sends this message again).
uint32 refused
