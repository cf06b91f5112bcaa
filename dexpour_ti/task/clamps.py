"""The names under which the env reports every counted clamp (no imports: the trainer's columns read them)."""

CLAMP_COUNTS = ("joint_limit_clamps", "joint_velocity_clamps", "drive_stop_clamps", "effort_saturations",
                "impulse_velocity_clamps", "depenetration_caps", "mug_depenetration_caps", "particle_mug_depenetration_caps",
                "particle_static_depenetration_caps", "particle_pair_depenetration_caps", "mug_friction_cone_clamps",
                "particle_sphere_overflow", "particle_sphere_depenetration_caps",
                "friction_cone_clamps", "speed_capped_particles", "pbf_capped_corrections", "neighbour_overflow", "room_wall_particles")
"""Per env and step in `info`, summed over the episode in `final_info`: every clamp or limit that could
hide a failure, counted (RobotInWorld.limit_clamp_count: a contact pushed a joint onto its stop;
ArticulationDynamics.velocity_clamp_count: a joint's velocity held at its limit by the drive step;
ArticulationDynamics.stop_clamp_count: a joint the drive step carried past its stop, held there;
ArticulationDynamics.effort_saturation_count: a drive at its effort limit (a motor at its torque limit:
physical, but a grip or a lift that saturates shows here);
RobotInWorld.impulse_velocity_clamp_count: by the contacts' move of the joints;
SphereContacts.depenetration_cap_count: an overlap deeper than a substep may resolve;
World's mug_depenetration_caps: the mug's overlap with a static shape, likewise;
World's particle_mug_depenetration_caps: a particle's overlap with the mug's wall, likewise;
World's particle_static_depenetration_caps: a particle's overlap with the floor, stand, bowl or walls, likewise;
World's particle_pair_depenetration_caps: two proxy spheres' overlap, likewise (0 with PBF);
World's mug_friction_cone_clamps: the mug sliding on a static shape (its friction at the cone);
SphereContacts.particle_sphere_overflow_count: a particle overlapping more spheres than it records
reactions for (the rest left to the next iteration);
SphereContacts.particle_sphere_depenetration_cap_count: a particle's overlap with a sphere deeper than a
substep may resolve;
SphereContacts.friction_cap_count: a robot-mug contact slid; World.clamp_counts: particle speeds at
the no-tunnelling cap, PBF corrections at their quarter-spacing cap, neighbours dropped by full lists,
particles of spilled liquid stopped by the room's walls at world_half_extent)."""
