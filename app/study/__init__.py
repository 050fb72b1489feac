"""The re-grasp study: across many realistic stitches, how often does each way of choosing a grasp force a
re-grasp? Pure computation (no bus): a stitch generator, the strategies, their outcomes and the summary."""
