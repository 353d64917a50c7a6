# @package _global_
preset:
  name: smoke
