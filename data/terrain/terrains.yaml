# terrains.yaml: what each terrain class of this folder means to pacer (read by
# `TerrainLibrary::load`; see README.md, "terrains.yaml"). One entry per class folder, keyed by
# the folder name. Unknown keys, unknown classes and folders without an entry are errors.
#
#   role:    the part the class plays in generated worlds.
#            campus: lawn, bed, hedge, rock, road, sidewalk (one class each),
#                    paving (any number, used in file order), scatter (any number: beds
#                    of their own, for classes with no other part)
#            novel:  ground (base patches), path (trails), feature (ponds, outcrops)
#   walkway: true if robots walk or drive on it (views are biased onto walkways); default false
#   tier:    realistic preference tier, 1 = most preferred; equal tiers are ties (kept in
#            file order); campus classes and novel kinds are ranked separately
#   themes:  novel only: scenes the kind is drawn more often in:
#            trail, beach, yard, field, snow, mud; default []
#   large:   novel only: as a feature, drawn large (lakes, ice sheets); default false
#
# Campus tiers (the realistic ordering of D_real and of the benchmark's seen worlds) extend the
# paper's example `concrete > pebble > grass > marble > bush`, ranked by robot safety and
# social norms:
# - concrete first: campus sidewalks are the surface a robot is expected to use;
# - asphalt, red_brick and yellow_brick tie just below it: hard, even and safe too, but asphalt
#   is mostly roads shared with cars, and brick plazas have joints that shake a small robot;
# - pebble_pavement (exposed aggregate) is paved but rougher, as in the paper;
# - mulch between grass and marble_rock: it lies in planted beds (a stronger social "keep off"
#   than a lawn) and is loose and soft, but unlike loose rock it does not trap a wheeled robot;
# - marble_rock and bush keep the paper's order: bush is the least traversable of all.
# Pavings are used in file order (red_brick, yellow_brick, pebble_pavement).
campus:
  concrete:        { role: sidewalk, walkway: true, tier: 1 }
  asphalt:         { role: road,     walkway: true, tier: 2 }
  red_brick:       { role: paving,   walkway: true, tier: 2 }
  yellow_brick:    { role: paving,   walkway: true, tier: 2 }
  pebble_pavement: { role: paving,   walkway: true, tier: 3 }
  grass:           { role: lawn,     tier: 4 }
  mulch:           { role: bed,      tier: 5 }
  marble_rock:     { role: rock,     tier: 6 }
  bush:            { role: hedge,    tier: 7 }

# Novel tiers (the benchmark's unseen worlds) are for a small wheeled robot that should keep to
# firm, even, dry ground.
novel:
  # tier 1: smooth flat paving
  limestone_paving:     { tier: 1, role: path,    themes: [yard], walkway: true }
  sandstone_flagstones: { tier: 1, role: path,    themes: [beach, yard], walkway: true }
  stone_mosaic_tan:     { tier: 1, role: path,    themes: [yard], walkway: true }
  terracotta_tiles:     { tier: 1, role: path,    themes: [yard], walkway: true }
  # tier 2: rigid decks, even but with gaps and slippery when wet
  wood_deck:            { tier: 2, role: path,    themes: [beach, yard], walkway: true }
  wood_planks:          { tier: 2, role: path,    themes: [beach, yard], walkway: true }
  metal_grating:        { tier: 2, role: path,    themes: [] }
  # tier 3: setts and cobbles, paved but bumpy
  granite_setts:        { tier: 3, role: path,    themes: [yard, snow], walkway: true }
  stone_setts:          { tier: 3, role: path,    themes: [yard], walkway: true }
  cobblestone_dark:     { tier: 3, role: path,    themes: [yard], walkway: true }
  cobblestone_grey:     { tier: 3, role: path,    themes: [yard], walkway: true }
  # tier 4: firm unpaved ground
  gravel_brown:         { tier: 4, role: path,    themes: [trail, yard, snow], walkway: true }
  gravel_dark:          { tier: 4, role: path,    themes: [trail, yard, snow], walkway: true }
  dirt:                 { tier: 4, role: path,    themes: [trail, field, mud] }
  clay:                 { tier: 4, role: path,    themes: [field, mud] }
  lakebed_dry:          { tier: 4, role: feature, themes: [mud] }
  dry_mud_cracked:      { tier: 4, role: ground,  themes: [field, mud] }
  # tier 5: vegetation and soft soil (grip is fine, but it is someone's field or lawn)
  dry_grass:            { tier: 5, role: ground,  themes: [trail, yard, field] }
  dry_grass_field:      { tier: 5, role: ground,  themes: [trail, yard, field] }
  moss:                 { tier: 5, role: ground,  themes: [trail] }
  forest_floor:         { tier: 5, role: ground,  themes: [trail] }
  dry_forest_litter:    { tier: 5, role: ground,  themes: [trail] }
  soil:                 { tier: 5, role: ground,  themes: [trail, yard, field, mud] }
  # tier 6: loose or uneven ground
  sand_fine:            { tier: 6, role: path,    themes: [beach] }
  ploughed_field:       { tier: 6, role: ground,  themes: [field] }
  rocky_dirt:           { tier: 6, role: feature, themes: [trail, beach, field, snow, mud] }
  rubble_ground:        { tier: 6, role: feature, themes: [] }
  # tier 7: deformable ground a robot sinks into
  sand_dunes:           { tier: 7, role: ground,  themes: [beach] }
  snow:                 { tier: 7, role: ground,  themes: [snow] }
  snow_crust:           { tier: 7, role: feature, themes: [snow] }
  mud:                  { tier: 7, role: ground,  themes: [field, mud] }
  mud_puddles:          { tier: 7, role: feature, themes: [field, mud] }
  mud_dark:             { tier: 7, role: ground,  themes: [field, mud] }
  # tier 8: ice
  ice_cracked:          { tier: 8, role: feature, themes: [snow, mud], large: true }
  ice_dark:             { tier: 8, role: feature, themes: [snow], large: true }
  # tier 9: not traversable
  granite_rock:         { tier: 9, role: feature, themes: [beach, snow] }
  volcanic_rock:        { tier: 9, role: feature, themes: [beach, snow] }
  water:                { tier: 9, role: feature, themes: [beach, mud], large: true }
