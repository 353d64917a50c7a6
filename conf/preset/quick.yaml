# @package _global_
preset:
  name: quick
