from calli.cli import main

main()
