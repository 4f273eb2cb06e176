from aura.app import main

main()
