"""The commented protocol template ``swarm study init NAME`` writes: every key, what it does."""

from __future__ import annotations

TEMPLATE = '''\
# swarm study protocol: the whole design of a study (swarm study run reads it).
# Changing it once a participant has run needs `swarm study run ... --new-version`.
format = 1

[study]
name = {name}
# shown before the first trial (live: the participant presses space to begin)
instructions = """
Steer the swarm of particles into the goal outlet (marked in the view).
Arrow keys (or the Falcon's grip) point the magnetic gradient; the swarm follows it.
Each trial starts when you press space and ends after its time.
"""
input = "keyboard"          # falcon | keyboard | mock | autopilot[:NAME] (as swarm steer --input)
counterbalance = "williams" # williams (balanced Latin square) | latin | random | fixed
seed = 1                    # random orders, trial start positions, simulated participants
repetitions = 2             # trials per condition per participant (after practice)
blocking = "condition"      # condition: each condition's repetitions form one block;
                            # repetition: each block runs every condition once

# options every condition shares: the keys of `swarm steer --config` (and haptics)
[trial]
network = "tree5"
duration = 30               # s
particles = 500

# one table per condition: any option of `swarm steer --config` (network, goal, start,
# flow, field, gradient-limit, duration, physics options, ...) and haptics (spring | guide
# | off, for a Falcon); a condition's own options win over [trial]'s
[conditions.low]
gradient-limit = 250        # mT/m

[conditions.medium]
gradient-limit = 500

[conditions.high]
gradient-limit = 1000

[practice]
trials = 2                  # before the first block, flagged practice = 1 in trials.csv
# condition = "medium"      # default: the participant's first condition
in_analysis = false         # practice trials are left out of the analysis by default

[breaks]
every = 1                   # a rest screen after every this many blocks (0: none)
rest_s = 30                 # its countdown, s

[questionnaires]
after_block = ["nasa-tlx", "likert"]  # nasa-tlx: six subscales 0-100 in steps of 5
nasa_tlx_weights = false    # true: also the 15 pairwise comparisons (weighted TLX)

[[likert]]
id = "confidence"           # the column likert_confidence
text = "I was confident that the swarm would reach the goal."
points = 7
anchors = ["strongly disagree", "strongly agree"]
'''


def template(name: str) -> str:
    import json

    return TEMPLATE.format(name=json.dumps(name, ensure_ascii=False))
