"""The paper's experiments on the simulator and the report that compares them."""
