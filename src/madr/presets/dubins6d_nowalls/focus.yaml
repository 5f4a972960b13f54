# The dubins6d focus preset, for the same two cars without walls: the relative
# reduction is exact here, so a grid of it is the truth over the whole box.
inherit: dubins6d/focus
system: dubins6d_nowalls
