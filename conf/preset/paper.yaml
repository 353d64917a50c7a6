# @package _global_
preset:
  name: paper
