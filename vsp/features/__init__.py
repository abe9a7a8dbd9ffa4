"""Features stage: turns tracked corners into the visual features the control laws servo on."""
