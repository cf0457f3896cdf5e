/* Minimal Cortex-M start-up for newlib with semihosting (rdimon), without crt0:
 * vector table; reset handler that enables the FPU (M4F), copies .data, clears
 * .bss, opens the semihosting console, runs main and exits QEMU with its status. */
extern int main(void);
extern void initialise_monitor_handles(void);
extern unsigned long __stack, __etext, __data_start__, __data_end__, __bss_start__, __bss_end__;

void Reset_Handler(void);
void Default_Handler(void);

static void semihosting_exit(int status) {
    /* SYS_EXIT_EXTENDED: {ADP_Stopped_ApplicationExit, status} */
    static unsigned long block[2];
    register unsigned long r0 __asm__("r0") = 0x20;
    register unsigned long *r1 __asm__("r1") = block;
    block[0] = 0x20026;
    block[1] = (unsigned long)status;
    __asm volatile("bkpt 0xab" : : "r"(r0), "r"(r1) : "memory");
}

void Reset_Handler(void) {
    unsigned long *src = &__etext, *dst = &__data_start__;
#if defined(__ARM_FP)
    /* Enable the FPU: full access to coprocessors CP10 and CP11 (CPACR). */
    *(volatile unsigned long *)0xE000ED88UL |= 0xFUL << 20;
    __asm volatile("dsb\n\tisb");
#endif
    while (dst < &__data_end__) *dst++ = *src++;
    for (dst = &__bss_start__; dst < &__bss_end__;) *dst++ = 0;
    initialise_monitor_handles();
    semihosting_exit(main());
    for (;;) {
    }
}

void Default_Handler(void) {
    semihosting_exit(99);
    for (;;) {
    }
}

__attribute__((section(".vectors"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))(&__stack), Reset_Handler, Default_Handler, Default_Handler,
    Default_Handler, Default_Handler, Default_Handler, 0, 0, 0, 0,
    Default_Handler, Default_Handler, 0, Default_Handler, Default_Handler,
};
