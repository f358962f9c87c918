# Cut from examples/bev/campus_a.png (see the README's "Writing a context"):
# one 32 x 32 patch of each terrain in view, from the rows nearest the robot.
# Each pair reads "I prefer the first terrain to the second".
#   patches/red_brick.png: crop [136, 32, 32, 32]
#   patches/grass.png: crop [104, 0, 32, 32]
#   patches/marble_rock.png: crop [72, 48, 32, 32]
patch_size: 32
pairs:
  - preferred: { file: patches/red_brick.png, terrain: red_brick }
    other:     { file: patches/grass.png, terrain: grass }
  - preferred: { file: patches/grass.png, terrain: grass }
    other:     { file: patches/marble_rock.png, terrain: marble_rock }
