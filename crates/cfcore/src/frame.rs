//! One call per frame: corners -> pose -> filter -> control.
