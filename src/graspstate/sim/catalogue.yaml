# The simulator's 16 deformable objects (docs/simulator.md explains every field).
# size_mm: full extents, x = grasp axis (between the fingers), z = height.
# Slip threshold ~ mass*g / (2*friction); damage threshold ~ (young * face area / width) * damage_limit_mm.
# Masses are light, like the real GSA objects (their appropriate grasps hold at the RG2's 3-6 N):
# the slip threshold sits at or below 3 N, so sliding grasps come from a loose width, as in every
# real sliding recording; damage thresholds fall inside 3-40 N and overlap across objects.
held_out: [tofu_box, yogurt_cup, bath_sponge]   # default test objects (one per shape)
objects:
  foam_cube:     {shape: box, size_mm: [50, 50, 50], mass_kg: 0.117, young_pa: 3.0e4, poisson: 0.30, damping: 0.002, friction: 0.25, damage_limit_mm: 12, rgb1: [0.90, 0.30, 0.10], rgb2: [0.10, 0.30, 0.90]}
  sponge_brick:  {shape: box, size_mm: [40, 70, 45], mass_kg: 0.183, young_pa: 3.5e4, poisson: 0.25, damping: 0.003, friction: 0.22, damage_limit_mm: 10, rgb1: [0.95, 0.85, 0.20], rgb2: [0.20, 0.60, 0.20]}
  tofu_box:      {shape: box, size_mm: [60, 45, 55], mass_kg: 0.200, young_pa: 6.0e4, poisson: 0.35, damping: 0.002, friction: 0.30, damage_limit_mm: 9,  rgb1: [0.95, 0.95, 0.90], rgb2: [0.60, 0.20, 0.20]}
  milk_carton:   {shape: box, size_mm: [70, 60, 90], mass_kg: 0.300, young_pa: 5.0e4, poisson: 0.30, damping: 0.002, friction: 0.25, damage_limit_mm: 8,  rgb1: [0.20, 0.40, 0.85], rgb2: [0.95, 0.95, 0.95]}
  tissue_pack:   {shape: box, size_mm: [80, 50, 40], mass_kg: 0.083, young_pa: 5.0e4, poisson: 0.20, damping: 0.004, friction: 0.20, damage_limit_mm: 16, rgb1: [0.85, 0.50, 0.70], rgb2: [0.95, 0.90, 0.95]}
  cake_box:      {shape: box, size_mm: [45, 45, 45], mass_kg: 0.067, young_pa: 1.8e4, poisson: 0.30, damping: 0.003, friction: 0.18, damage_limit_mm: 11, rgb1: [0.55, 0.35, 0.20], rgb2: [0.95, 0.80, 0.55]}
  soda_can:      {shape: cylinder, size_mm: [55, 55, 110], mass_kg: 0.133, young_pa: 4.2e4, poisson: 0.30, damping: 0.002, friction: 0.25, damage_limit_mm: 8,  rgb1: [0.85, 0.10, 0.10], rgb2: [0.90, 0.90, 0.90]}
  water_bottle:  {shape: cylinder, size_mm: [60, 60, 120], mass_kg: 0.267, young_pa: 4.0e4, poisson: 0.30, damping: 0.002, friction: 0.25, damage_limit_mm: 7,  rgb1: [0.30, 0.70, 0.95], rgb2: [0.10, 0.20, 0.50]}
  paper_cup:     {shape: cylinder, size_mm: [70, 70, 85], mass_kg: 0.067, young_pa: 1.5e4, poisson: 0.25, damping: 0.004, friction: 0.20, damage_limit_mm: 10, rgb1: [0.95, 0.95, 0.85], rgb2: [0.30, 0.55, 0.30]}
  yogurt_cup:    {shape: cylinder, size_mm: [65, 65, 70], mass_kg: 0.100, young_pa: 4.0e4, poisson: 0.30, damping: 0.003, friction: 0.25, damage_limit_mm: 9,  rgb1: [0.95, 0.60, 0.65], rgb2: [0.95, 0.95, 0.95]}
  juice_tube:    {shape: cylinder, size_mm: [40, 40, 100], mass_kg: 0.067, young_pa: 3.0e4, poisson: 0.30, damping: 0.002, friction: 0.22, damage_limit_mm: 9,  rgb1: [0.95, 0.55, 0.10], rgb2: [0.20, 0.70, 0.30]}
  stress_ball:   {shape: ellipsoid, size_mm: [60, 60, 60], mass_kg: 0.117, young_pa: 4.0e4, poisson: 0.35, damping: 0.003, friction: 0.20, damage_limit_mm: 13, rgb1: [0.60, 0.20, 0.80], rgb2: [0.95, 0.85, 0.20]}
  rubber_egg:    {shape: ellipsoid, size_mm: [45, 45, 60], mass_kg: 0.200, young_pa: 9.0e4, poisson: 0.35, damping: 0.002, friction: 0.22, damage_limit_mm: 8,  rgb1: [0.95, 0.90, 0.70], rgb2: [0.70, 0.50, 0.30]}
  plush_ball:    {shape: ellipsoid, size_mm: [70, 70, 70], mass_kg: 0.067, young_pa: 1.5e4, poisson: 0.20, damping: 0.005, friction: 0.20, damage_limit_mm: 16, rgb1: [0.30, 0.80, 0.80], rgb2: [0.95, 0.40, 0.40]}
  dough_roll:    {shape: ellipsoid, size_mm: [50, 80, 50], mass_kg: 0.133, young_pa: 4.0e4, poisson: 0.40, damping: 0.004, friction: 0.30, damage_limit_mm: 8,  rgb1: [0.90, 0.80, 0.60], rgb2: [0.50, 0.35, 0.20]}
  bath_sponge:   {shape: ellipsoid, size_mm: [55, 75, 45], mass_kg: 0.100, young_pa: 3.5e4, poisson: 0.25, damping: 0.003, friction: 0.25, damage_limit_mm: 11, rgb1: [0.20, 0.85, 0.45], rgb2: [0.95, 0.95, 0.30]}
