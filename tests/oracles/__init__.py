"""Independent oracles the product is checked against (closed-form math, other libraries)."""
