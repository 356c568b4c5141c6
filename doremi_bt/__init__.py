"""doremi_bt: DoReMi plan monitoring and recovery on py_trees."""
