"""Coverage: the objectives the greedy maximises, as coverage instances over frames.

:mod:`.coverage` (concept pixels), :mod:`.quality` (sharpness-weighted pixels) and
:mod:`.spread` (appearance representation).
"""
