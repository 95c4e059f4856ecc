//! glTF 2.0, USD, OBJ, BVH and JSON export; BVH retargeting
