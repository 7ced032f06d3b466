# Storm ensemble of the main job (README, "Ensembles"): the field seawall of
# config/seawall_overflow_twin.yaml in the 30-s Kamaishi 2011 window from 1465 s, 9 members:
# bag starts 20 ms apart (the spread seen between single runs) x the level factors of the bag's
# stated uncertainty (-30 %, nominal, +50 %).
# Run: isph-twin ensemble config/ensemble_kamaishi.yaml --out out/ensemble_kamaishi
# Paths are relative to this file's folder.
case: seawall_overflow
config: seawall_overflow_twin.yaml
storms:
  - name: kamaishi
    bag: ../bags/kamaishi_2011
    start: 1465.0
    duration: 30.0
grid:
  bag_start_shift: [-0.02, 0.0, 0.02]
  forcing.factor: [0.7, 1.0, 1.5]
