# Recovery (issue #16 item 3) where backing out cannot help: a 1 m deep cart stands against the
# followed (left) wall of generated/straight_corridor, leaving a 1 m gap to the right wall that
# the wall follower cannot thread (it turns along the cart's face into the right wall). Safety
# holds it; recovery backs out (1, 2, then 3 m), autonomy drives into the same pocket again each
# time, and after max_attempts (3) recovery gives up (at 31.9 s) and says why: the car stays held,
# without a collision. Turning round is switched off here (recovery.turn_around: false); with it on,
# the same world is cart_turn_round.yaml.
name: cart_dead_end
description: a cart leaving a gap too narrow for the wall follower; recovery tries three times, then gives up
map: generated/straight_corridor
start: {x: 1.5, y: 2.4, yaw: 0.0}
side: left
desired_distance: 0.6
speed: 1.0
end:
  reach: {x: 15.0, y: 2.4, radius: 0.6}
  time_limit: 40.0
obstacles:
  - {kind: box, name: cart, x: 8.0, y: 2.5, length: 0.6, width: 1.0}
params:
  recovery: {turn_around: false}
seed: 0
