"""goc-bag: runs recorded as ROS 2 bags (MCAP) and replayed through perception and GoC-MPC.

``goc record [overrides]`` runs an episode like ``goc run`` and writes it with standard
messages (:mod:`goc_bag.writer`); ``goc run perception=replay replay.path=FILE.mcap``
plays a bag back (:mod:`goc_bag.world`, :mod:`goc_bag.perception`). Pure Python through
``rosbags``: no ROS install needed.
"""
