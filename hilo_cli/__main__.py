from hilo_cli.cli.app import main

main()
