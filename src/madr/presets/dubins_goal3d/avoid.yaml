# The avoid game of the same car (stay clear of the obstacle and the walls
# for 4 s, whatever the wind): the value `madr evaluate filter` needs for the
# system's go-to-goal task. The quick budget.
inherit: dubins_goal3d/quick
objective: avoid
