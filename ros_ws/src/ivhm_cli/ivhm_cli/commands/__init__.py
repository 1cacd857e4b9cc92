"""The subcommands of ``ivhm``, one module each: ``HELP`` (one line), ``add_arguments(parser)``,
``needs_ros(args)`` (whether it starts ROS nodes) and ``main(args)`` (the exit status)."""

#: The subcommands in the order ``ivhm --help`` lists them: modules of this package.
COMMANDS = ('run', 'node', 'replay', 'report', 'bench', 'campaign')
