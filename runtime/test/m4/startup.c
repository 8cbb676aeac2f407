/* Minimal Cortex-M4F start for qemu mps2-an386: vector table, FPU on, .data/.bss set up, then newlib's _start
 * (rdimon: semihosting stdio and exit). */
#include <stdint.h>
extern uint32_t __etext, __data_start__, __data_end__, __bss_start__, __bss_end__, __stack_top;
extern void _start(void);
void cc_reset(void);
static void cc_fault(void) { for (;;) { } }
static volatile uint32_t cc_wraps;
static void cc_systick(void) { cc_wraps++; }
/* entry 0 is the initial stack pointer, the others handlers: a union, since ISO C (-pedantic) has no conversion
 * of an object pointer to a function pointer */
typedef union { uint32_t *stack; void (*handler)(void); } cc_vector;
__attribute__((section(".vectors"), used)) static const cc_vector cc_vectors[16] = {
    {.stack = &__stack_top}, {.handler = cc_reset}, {.handler = cc_fault}, {.handler = cc_fault},
    {.handler = cc_fault}, {.handler = cc_fault}, {.handler = cc_fault}, {0}, {0}, {0}, {0}, {.handler = cc_fault},
    {.handler = cc_fault}, {0}, {.handler = cc_fault}, {.handler = cc_systick}};

#define CC_SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define CC_SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define CC_SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define CC_CPU_HZ 25000000.0 /* mps2-an386 SYSCLK: SysTick counts it */

/* Seconds of the emulated CPU's clock since start (SysTick, 24 bits, wraps counted). Under qemu -icount shift=0
 * virtual time advances 1 ns per instruction, so this times in instructions, not host time. */
double cc_target_seconds(void)
{
    uint32_t wraps, value;
    do {
        wraps = cc_wraps;
        value = CC_SYST_CVR;
    } while (wraps != cc_wraps);
    return ((double)wraps * 16777216.0 + (double)(0xFFFFFFu - value)) / CC_CPU_HZ;
}
void cc_reset(void)
{
    uint32_t *src = &__etext, *dst = &__data_start__;
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;  /* CPACR: CP10, CP11 full access (the FPU) */
    __asm volatile("dsb\n isb");
    while (dst < &__data_end__) { *dst++ = *src++; }
    CC_SYST_RVR = 0xFFFFFFu;
    CC_SYST_CVR = 0u;
    CC_SYST_CSR = 7u; /* enable, interrupt, processor clock */
    _start();
    for (;;) { }
}
