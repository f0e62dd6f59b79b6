"""Body spheres: spheres fixed in the links, covers of the collision primitives, and compact sets fitted to the meshes."""
