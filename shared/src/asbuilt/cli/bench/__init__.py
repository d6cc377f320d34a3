"""One module per `asbuilt bench` benchmark, each with add_arguments(parser) and run(args)."""
