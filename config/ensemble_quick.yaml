# Quick storm ensemble (the tests' and the benchmark's): 4 members of the field seawall
# (config/seawall_overflow_twin.yaml) in 3-s windows of the Kamaishi 2011 bag from 1469 s, the
# start of the overflow: 2 bag start shifts x 2 factors on the level (within the bag's stated
# -30 %/+50 %). Run: isph-twin ensemble config/ensemble_quick.yaml --out out/ensemble_quick
# Paths are relative to this file's folder.
case: seawall_overflow
config: seawall_overflow_twin.yaml
set:
  output_interval: 0.5
storms:
  - name: kamaishi
    bag: ../bags/kamaishi_2011
    start: 1469.0
    duration: 3.0
grid:
  bag_start_shift: [0.0, 0.02]
  forcing.factor: [1.0, 1.5]
