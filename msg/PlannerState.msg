# planner_node's state, published on every control tick and on every change.
Header header
string state          # idle, waiting (running, but no usable images or tf now), running, done,
                      # aborted (by request, step budget, planner error), fault (ik_node stopped answering)
string planner        # act, random, ...
uint32 step           # steps commanded in this episode
float64 elapsed_s     # simulated time since the episode started
string message        # why it stopped, or what it waits for
float64 step_compute_s  # wall-clock seconds the planner took to choose the last action
